//! Helpers shared by the integration tests.

use fimrh_core::config::{AgentConfig, Config};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Run `fimrh` with arguments.
pub fn fimrh(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fimrh"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("the fimrh binary runs")
}

/// Run `fimrh` with arguments, which must succeed; its stdout.
pub fn fimrh_ok(args: &[&str]) -> String {
    let o = fimrh(args);
    assert_eq!(o.status.code(), Some(0), "{args:?}: {}", stderr(&o));
    String::from_utf8(o.stdout).expect("utf-8")
}

/// `fimrh sim CONFIG --out OUT`, which must succeed.
pub fn sim_ok(config: &Path, out: &Path) {
    fimrh_ok(&[
        "sim",
        config.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
    ]);
}

/// A fresh, empty scratch directory unique to this test.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fimrh-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir
}

/// Text of a file.
pub fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// stderr as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// config/quick.toml, parsed.
pub fn quick() -> Config {
    Config::from_toml(&read(&root().join("config/quick.toml"))).expect("config/quick.toml")
}

/// A config file of `quick.toml` changed by `edit`, validated and written into `dir` (as
/// `config.toml`).
pub fn quick_config(dir: &Path, edit: impl FnOnce(&mut Config)) -> PathBuf {
    let mut c = quick();
    edit(&mut c);
    write_config(dir, "config.toml", &c)
}

/// Write `config` (validated) into `dir` as `name`.
pub fn write_config(dir: &Path, name: &str, config: &Config) -> PathBuf {
    config.validate().expect("a valid test config");
    let p = dir.join(name);
    std::fs::write(&p, toml::to_string(config).expect("encode config")).expect("write config");
    p
}

/// An agent starting at `start`.
pub fn agent(start: [f64; 3]) -> AgentConfig {
    AgentConfig { start }
}

/// Tests that start iceoryx2 nodes hold this lock: creating a node removes the resources of
/// every dead node on the host, which would hide what the fault tests look for.
pub fn runtime_lock() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}
