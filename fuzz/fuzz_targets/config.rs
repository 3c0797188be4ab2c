//! Any bytes given to the config parser: a `Config` or a `ConfigError`, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(c) = fimrh_core::config::Config::from_toml(text) {
            // Accepted means validated.
            assert!(c.steps >= 1 && c.planner.horizon >= 1 && c.world.sensors >= 1);
        }
    }
});
