//! Repair at start: what a process killed while it created its node, a service or a port leaves
//! behind, and iceoryx2 0.10 itself never removes.
//!
//! iceoryx2 writes each of its files in a creation mode first (0600 for static files, 0200 for
//! shared memory) and gives it its final mode once it is complete; its own listings skip files
//! still in the creation mode. A process killed in between leaves:
//!
//! - a shared-memory segment still at 0200, or 0 bytes long: opening it waits for ever (0 bytes)
//!   or fails after iceoryx2's creation timeout, and every later node creation opens it while it
//!   cleans up dead nodes;
//! - a service's static config still at 0600: every later open of that service fails with
//!   `HangsInCreation`;
//! - a `.service_tag`, `.port_tag` or `node.details` file still at 0600 in a dead node's folder:
//!   iceoryx2's cleanup skips it, then cannot remove the folder (not empty), and reports the
//!   node dead on every later start.
//!
//! Each such file is removed only once it is older than [`AGE`] (longer than iceoryx2's
//! creation timeout, so its creator is gone), and a node's files only when iceoryx2 itself says
//! the node is dead (its owner's lock is released). A tag is created before whatever it guards,
//! so an unfinished tag guards nothing.

use iceoryx2::config::Config;
use iceoryx2::node::{NodeState, NodeView};
use iceoryx2::prelude::*;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

/// Age after which a file still in its creation mode has no live creator: longer than
/// iceoryx2's `global.creation-timeout` (1 s by default).
pub const AGE: Duration = Duration::from_secs(2);

/// Where iceoryx2 keeps shared memory segments.
const SHM: &str = "/dev/shm";

/// What [`repair_leftovers`] did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Repair {
    /// The files it removed.
    pub removed: Vec<PathBuf>,
    /// Dead nodes whose resources iceoryx2 still cannot remove: what a user would delete (the
    /// node's folder and its monitor files), once no iceoryx2 program of the node's user runs.
    pub stuck: Vec<PathBuf>,
    /// Dead nodes whose resources were removed.
    pub cleaned: usize,
}

fn old(m: &std::fs::Metadata) -> bool {
    let changed =
        SystemTime::UNIX_EPOCH + Duration::from_secs(u64::try_from(m.ctime()).unwrap_or(0));
    m.modified()
        .ok()
        .and_then(|t| t.elapsed().ok())
        .is_some_and(|e| e > AGE)
        && changed.elapsed().is_ok_and(|e| e > AGE)
}

/// The plain files of `dir` with their names and metadata (none if it cannot be read).
fn files(dir: &Path) -> Vec<(PathBuf, String, std::fs::Metadata)> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter_map(|e| {
            let m = e.path().symlink_metadata().ok()?;
            m.is_file()
                .then(|| (e.path(), e.file_name().to_string_lossy().into_owned(), m))
        })
        .collect()
}

fn mode(m: &std::fs::Metadata) -> u32 {
    m.permissions().mode() & 0o777
}

/// Ids of the dead nodes under `config`, after asking iceoryx2 to remove each one's resources;
/// only those it could not remove are returned.
fn dead_and_stuck(config: &Config, cleaned: &mut usize) -> Vec<u128> {
    let mut stuck = Vec::new();
    let _ = Node::<ipc::Service>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            let id = view.id().value();
            match view.try_remove_stale_resources() {
                Ok(_) => *cleaned += 1,
                Err(_) => stuck.push(id),
            }
        }
        CallbackProgression::Continue
    });
    stuck
}

/// Remove the leftovers of killed iceoryx2 processes under iceoryx2's global config (its root
/// folder, its prefix, and /dev/shm), and the resources of every dead node. Call it before
/// creating a node: a zero-length segment would make the creation itself wait for ever.
pub fn repair_leftovers() -> Repair {
    crate::channel::nodes::quiet_defaults();
    let config = Config::global_config();
    let prefix = config.global.prefix.to_string();
    let root = PathBuf::from(config.global.root_path().to_string());
    let mut repair = Repair::default();
    let remove = |p: &Path, removed: &mut Vec<PathBuf>| {
        if std::fs::remove_file(p).is_ok() {
            removed.push(p.to_path_buf());
        }
    };
    // 1. Shared memory whose creator died before initialising it.
    for (p, n, m) in files(Path::new(SHM)) {
        if n.starts_with(&prefix) && (mode(&m) & 0o400 == 0 || m.len() == 0) && old(&m) {
            remove(&p, &mut repair.removed);
        }
    }
    // 2. Service static configs that never left creation.
    for (p, n, m) in files(&root.join("services")) {
        if n.starts_with(&prefix) && n.ends_with(".service") && mode(&m) == 0o600 && old(&m) {
            remove(&p, &mut repair.removed);
        }
    }
    // 3. Dead nodes iceoryx2 cannot remove: drop the unfinished files it skips, and retry.
    let nodes = root.join("nodes");
    let stuck = dead_and_stuck(config, &mut repair.cleaned);
    if stuck.is_empty() {
        return repair;
    }
    for id in &stuck {
        for (p, n, m) in files(&nodes.join(id.to_string())) {
            let unfinished =
                n.ends_with(".service_tag") || n.ends_with(".port_tag") || n.ends_with(".details");
            if n.starts_with(&prefix) && unfinished && mode(&m) == 0o600 {
                remove(&p, &mut repair.removed);
            }
        }
    }
    for id in dead_and_stuck(config, &mut repair.cleaned) {
        repair.stuck.push(nodes.join(id.to_string()));
        repair
            .stuck
            .push(nodes.join(format!("{prefix}{id}.node_monitor*")));
    }
    repair
}
