//! Helpers shared by the integration tests.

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

/// A config file with `quick.toml`'s content changed by `edit`, written into `dir`.
pub fn quick_config(dir: &Path, edit: impl Fn(String) -> String) -> PathBuf {
    let text = edit(read(&root().join("config/quick.toml")));
    let p = dir.join("config.toml");
    std::fs::write(&p, text).expect("write config");
    p
}

/// Tests that start iceoryx2 nodes hold this lock: creating a node removes the resources of
/// every dead node on the host, which would hide what the fault tests look for.
pub fn runtime_lock() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}
