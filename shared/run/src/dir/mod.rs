//! The run folder: every file a run writes, its name, its row type, its one writer and its one
//! reader.
//!
//! | file | written by | rows |
//! |---|---|---|
//! | `config.toml` | the launcher, before any process starts | the config with `[runtime]` resolved |
//! | `trajectory.csv` | `sim`, the world | [`TrajectoryPoint`](fimrh_core::closed_loop::TrajectoryPoint) |
//! | `estimates.csv` | `sim`, the estimator | [`EstimateRow`] |
//! | `truth.csv` | `sim`, the world | [`TruthRow`] |
//! | `summary.json` | `sim`, the launcher | [`Summary`] |
//! | `world.csv` | the world | [`WorldRow`] |
//! | `estimator.csv` | the estimator | [`EstimatorRow`] |
//! | `planner.csv` | the coordinator | [`PlannerRow`] |
//! | `measurements.csv` | the world, as it goes | [`measurements`] |
//! | `events.csv` | the launcher, as it goes | [`EventRow`] |
//! | `resources.csv` | the launcher, as it goes | [`ResourceRow`] |
//!
//! Final files are written whole to a temporary name, synced, and renamed, so a run that fails
//! (a full disk, a kill) leaves no final file that looks complete. The logs that grow during a
//! run are appended line by line and flushed ([`LiveTable`]), so a long run can be watched.
//!
//! A folder is [`claim`]ed before a run writes into it: the claim holds a lock for the whole
//! run (a second run into a busy folder is refused), checks up front that the folder can be
//! written, and removes the files an earlier run left there, so no folder ever holds files of
//! two runs.

mod load;
pub mod measurements;
mod rows;
mod summary;
mod table;

pub use load::load;
pub use rows::{EstimateRow, EstimatorRow, EventRow, PlannerRow, ResourceRow, TruthRow, WorldRow};
pub use summary::{write_sim, Summary};
pub use table::{header, line, parse, read, table, Fields, Record, Row};

use std::fs::File;
use std::io::{BufWriter, Write as _};
use std::marker::PhantomData;
use std::path::{Path, PathBuf};

/// `config.toml`: the config the run used, `[runtime]` included.
pub const CONFIG: &str = "config.toml";
/// `trajectory.csv`: where each measurement was taken.
pub const TRAJECTORY: &str = "trajectory.csv";
/// `estimates.csv`: the estimate after each step.
pub const ESTIMATES: &str = "estimates.csv";
/// `truth.csv`: the true sensors.
pub const TRUTH: &str = "truth.csv";
/// `summary.json`: final errors, tr F⁻¹, timings, search counts.
pub const SUMMARY: &str = "summary.json";
/// `world.csv`: the world's step times.
pub const WORLD_LOG: &str = "world.csv";
/// `estimator.csv`: the estimator's step times and costs.
pub const ESTIMATOR_LOG: &str = "estimator.csv";
/// `planner.csv`: the coordinator's planning steps.
pub const PLANNER_LOG: &str = "planner.csv";
/// `events.csv`: processes started, exited, restarted.
pub const EVENTS: &str = "events.csv";
/// `resources.csv`: every process's memory and CPU time, each second.
pub const RESOURCES: &str = "resources.csv";

/// Every file a run may write into its folder (`sim` writes some of them), and so every file a
/// new run removes first.
pub const RUN_FILES: [&str; 11] = [
    CONFIG,
    TRAJECTORY,
    ESTIMATES,
    TRUTH,
    SUMMARY,
    WORLD_LOG,
    ESTIMATOR_LOG,
    PLANNER_LOG,
    measurements::LOG_FILE,
    EVENTS,
    RESOURCES,
];

/// The lock file a claimed folder holds.
pub const LOCK_FILE: &str = ".fimrh.lock";

/// A folder that cannot be used as an output folder: refused before anything runs.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OutError {
    /// Another fimrh process writes into it.
    #[error(
        "--out {}: another fimrh process is writing into this folder (it holds {}); wait for \
         it to finish or choose another folder",
        path.display(),
        path.join(LOCK_FILE).display()
    )]
    Busy {
        /// The folder.
        path: PathBuf,
    },
    /// It is not a folder.
    #[error("--out {}: not a folder", path.display())]
    NotAFolder {
        /// The path.
        path: PathBuf,
    },
    /// It cannot be made or written into.
    #[error("--out {}: cannot write into it: {source}", path.display())]
    Unwritable {
        /// The folder or the file that could not be made.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

/// A claimed output folder: its lock is held until this is dropped.
#[derive(Debug)]
pub struct Claim {
    _lock: nix::fcntl::Flock<File>,
    path: PathBuf,
}

impl Claim {
    /// The folder.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Claim `out` as this process's output folder: make it, check that it is a folder that can be
/// written, lock it (refused if another fimrh process holds it), and remove the files of
/// `finals` and the temporary files an earlier, killed writer left.
pub fn claim(out: &Path, finals: &[&str]) -> Result<Claim, OutError> {
    let unwritable = |path: &Path| {
        let path = path.to_path_buf();
        move |source| OutError::Unwritable { path, source }
    };
    if out.exists() && !out.is_dir() {
        return Err(OutError::NotAFolder {
            path: out.to_path_buf(),
        });
    }
    std::fs::create_dir_all(out).map_err(|source| match out.is_dir() {
        true => OutError::Unwritable {
            path: out.to_path_buf(),
            source,
        },
        false if out.ancestors().skip(1).any(|a| a.is_file()) => OutError::NotAFolder {
            path: out.to_path_buf(),
        },
        false => OutError::Unwritable {
            path: out.to_path_buf(),
            source,
        },
    })?;
    let lock_path = out.join(LOCK_FILE);
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&lock_path)
        .map_err(unwritable(&lock_path))?;
    let lock = nix::fcntl::Flock::lock(file, nix::fcntl::FlockArg::LockExclusiveNonblock).map_err(
        |(_, errno)| match errno {
            nix::errno::Errno::EWOULDBLOCK => OutError::Busy {
                path: out.to_path_buf(),
            },
            e => OutError::Unwritable {
                path: lock_path.clone(),
                source: e.into(),
            },
        },
    )?;
    // A probe: a folder can take a lock file and still refuse new files (a full disk).
    write_atomic(out, ".fimrh.probe", "").map_err(|e| match e {
        DirError::Io { path, source } => OutError::Unwritable { path, source },
        other => OutError::Unwritable {
            path: out.to_path_buf(),
            source: std::io::Error::other(other.to_string()),
        },
    })?;
    let _ = std::fs::remove_file(out.join(".fimrh.probe"));
    let stale_tmp = |name: &str| {
        name.starts_with('.')
            && name.contains(".tmp")
            && finals.iter().any(|f| name.starts_with(&format!(".{f}.")))
    };
    if let Ok(entries) = std::fs::read_dir(out) {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if finals.contains(&name.as_str()) || stale_tmp(&name) {
                std::fs::remove_file(e.path()).map_err(unwritable(&e.path()))?;
            }
        }
    }
    Ok(Claim {
        _lock: lock,
        path: out.to_path_buf(),
    })
}

/// A run folder file that cannot be written or read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DirError {
    /// Reading or writing failed.
    #[error("cannot access {}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A file does not hold what its writer writes.
    #[error("{file} line {line}: {what}")]
    Parse {
        /// The file's name in the run folder.
        file: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        what: String,
    },
    /// Encoding a file failed.
    #[error("cannot encode {file}: {what}")]
    Encode {
        /// The file's name.
        file: String,
        /// Why.
        what: String,
    },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> DirError + '_ {
    move |source| DirError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Write `contents` to `dir/name` atomically: to a temporary name in `dir` first, synced (a full
/// disk shows here at the latest), then renamed, so `dir/name` is either absent, the old file,
/// or the whole new one. Creates `dir`.
pub fn write_atomic(dir: &Path, name: &str, contents: &str) -> Result<(), DirError> {
    write_atomic_with(dir, name, |tmp| {
        File::create(tmp).and_then(|mut f| {
            f.write_all(contents.as_bytes())?;
            f.sync_all()
        })
    })
}

/// Like [`write_atomic`], for a writer that writes the file itself: `write` gets the temporary
/// path to write (its extension is that of `name`), which is renamed to `dir/name` if it
/// succeeds and removed if it fails.
pub fn write_atomic_with(
    dir: &Path,
    name: &str,
    write: impl FnOnce(&Path) -> std::io::Result<()>,
) -> Result<(), DirError> {
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let path = dir.join(name);
    let ext = Path::new(name)
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.{}.tmp{ext}", std::process::id()));
    if let Err(e) = write(&tmp).and_then(|()| std::fs::rename(&tmp, &path)) {
        let _ = std::fs::remove_file(&tmp);
        return Err(DirError::Io { path, source: e });
    }
    Ok(())
}

/// Write the table of `rows` to `dir/name` atomically.
pub fn write_table<'a, R: Row + 'a>(
    dir: &Path,
    name: &str,
    rows: impl IntoIterator<Item = &'a R>,
) -> Result<(), DirError> {
    write_atomic(dir, name, &table(rows))
}

/// A table that grows while the run goes on: the header at creation, then one flushed line per
/// row. Writing is best effort: the run's results do not depend on these files, so the first
/// failure is reported once and the file is given up.
#[derive(Debug)]
pub struct LiveTable<R: Row> {
    name: &'static str,
    file: Option<BufWriter<File>>,
    line: String,
    rows: PhantomData<R>,
}

impl<R: Row> LiveTable<R> {
    /// Create (or replace) `dir/name` with its header.
    pub fn create(dir: &Path, name: &'static str) -> Result<Self, DirError> {
        let path = dir.join(name);
        let mut file = BufWriter::new(File::create(&path).map_err(io(&path))?);
        writeln!(file, "{}", header::<R>())
            .and_then(|()| file.flush())
            .map_err(io(&path))?;
        Ok(Self {
            name,
            file: Some(file),
            line: String::new(),
            rows: PhantomData,
        })
    }

    /// Append a row. `Err` with a message the first time writing fails (the file is then given
    /// up and later rows are dropped).
    pub fn push(&mut self, row: &R) -> Result<(), String> {
        let Some(f) = &mut self.file else {
            return Ok(());
        };
        self.line.clear();
        line(row, &mut self.line);
        if let Err(e) = f.write_all(self.line.as_bytes()).and_then(|()| f.flush()) {
            self.file = None;
            return Err(format!("cannot write {}: {e}; giving it up", self.name));
        }
        Ok(())
    }
}
