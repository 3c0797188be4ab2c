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
//! The tables are standard CSV, written and read by the `csv` crate ([`Row`]): a field with a
//! comma, a quote or a line end is quoted, and a row with another number of fields than its
//! header is refused, naming the file and the line.
//!
//! A folder is [`claim`]ed before a run writes into it: the claim holds a lock for the whole
//! run (a second run into a busy folder is refused), checks up front that the folder takes new
//! data (a probe of [`PROBE_BYTES`] real bytes, so a full disk is refused before the run
//! computes anything), and removes the files an earlier run left there, so no folder ever
//! holds files of two runs.

mod load;
pub mod measurements;
mod rows;
mod summary;
mod table;

pub use load::load;
pub use rows::{EstimateRow, EstimatorRow, EventRow, PlannerRow, ResourceRow, TruthRow, WorldRow};
pub use summary::{write_sim, Summary};
pub use table::{header, parse, parse_keyed, read, read_keyed, table, Fields, Record, Row};

use std::fs::File;
use std::io::Write as _;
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

/// `pool-secret`: the secret remote workers join with, made by the run when `pool.secret_file`
/// is not given (mode 0600).
pub const POOL_SECRET: &str = "pool-secret";

/// Every file a run may write into its folder (`sim` writes some of them), and so every file a
/// new run removes first (a new run's pool secret is a fresh one).
pub const RUN_FILES: [&str; 12] = [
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
    POOL_SECRET,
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
    /// The filesystem that holds it is full (or the user's quota is spent).
    #[error(
        "--out {}: no space left on the filesystem that holds it (a probe of {} KiB could not \
         be written: {cause}); free some space or choose another folder",
        path.display(),
        PROBE_BYTES / 1024
    )]
    NoSpace {
        /// The folder.
        path: PathBuf,
        /// The write's error.
        cause: std::io::Error,
    },
    /// It cannot be made or written into.
    #[error("--out {}: cannot write into it: {cause}", path.display())]
    Unwritable {
        /// The folder or the file that could not be made.
        path: PathBuf,
        /// Why.
        cause: std::io::Error,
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
        move |cause| OutError::Unwritable { path, cause }
    };
    if out.exists() && !out.is_dir() {
        return Err(OutError::NotAFolder {
            path: out.to_path_buf(),
        });
    }
    std::fs::create_dir_all(out).map_err(|source| match out.is_dir() {
        true => OutError::Unwritable {
            path: out.to_path_buf(),
            cause: source,
        },
        false if out.ancestors().skip(1).any(|a| a.is_file()) => OutError::NotAFolder {
            path: out.to_path_buf(),
        },
        false => OutError::Unwritable {
            path: out.to_path_buf(),
            cause: source,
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
                cause: e.into(),
            },
        },
    )?;
    probe(out)?;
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

/// The size of the probe [`claim`] writes: 64 KiB, at least one whole block of data on any
/// filesystem (blocks are at most 64 KiB), so a full filesystem refuses it. An empty probe is
/// not enough: creating a file takes no data block, and a few bytes can fit inline in the
/// inode or in a block that is partly used, so a full disk (a full tmpfs, for one) takes them.
pub const PROBE_BYTES: usize = 64 * 1024;

/// The probe's file name in the folder.
const PROBE: &str = ".fimrh.probe";

/// Check that `out` takes new data: write [`PROBE_BYTES`] bytes into a probe file and remove
/// it. Not synced: filesystems report a full disk when a write asks for blocks (ext4, XFS and
/// btrfs reserve them then; tmpfs allocates them), so the write itself fails.
fn probe(out: &Path) -> Result<(), OutError> {
    let path = out.join(PROBE);
    let written = File::create(&path).and_then(|mut f| f.write_all(&vec![0u8; PROBE_BYTES]));
    let removed = std::fs::remove_file(&path);
    match written.and(removed) {
        Ok(()) => Ok(()),
        Err(source) if is_no_space(&source) => Err(OutError::NoSpace {
            path: out.to_path_buf(),
            cause: source,
        }),
        Err(cause) => Err(OutError::Unwritable { path, cause }),
    }
}

/// True for a full filesystem or a spent quota.
fn is_no_space(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::StorageFull | std::io::ErrorKind::QuotaExceeded
    )
}

/// A run folder file that cannot be written or read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DirError {
    /// Reading or writing failed.
    #[error("cannot access {}: {cause}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The cause.
        cause: std::io::Error,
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
        cause: source,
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
    let tmp = tmp_path(dir, name);
    if let Err(e) = write(&tmp).and_then(|()| std::fs::rename(&tmp, &path)) {
        let _ = std::fs::remove_file(&tmp);
        return Err(DirError::Io { path, cause: e });
    }
    Ok(())
}

/// The temporary name in `dir` under which `name` is written before it is renamed to its own
/// (hidden, this process's, with `name`'s extension).
fn tmp_path(dir: &Path, name: &str) -> PathBuf {
    let ext = Path::new(name)
        .extension()
        .map(|e| format!(".{}", e.to_string_lossy()))
        .unwrap_or_default();
    dir.join(format!(".{name}.{}.tmp{ext}", std::process::id()))
}

/// Write the table of `rows` to `dir/name` atomically.
pub fn write_table<'a, R: Row + 'a>(
    dir: &Path,
    name: &str,
    rows: impl IntoIterator<Item = &'a R>,
) -> Result<(), DirError> {
    write_atomic_with(dir, name, |tmp| {
        let mut w = table::TableWriter::new::<R>(File::create(tmp)?)?;
        for r in rows {
            w.row(r)?;
        }
        w.into_inner()?.sync_all()
    })
}

/// [`write_table`] of a table led by the columns `keys` (names chosen at run time, such as a
/// sweep's keys): each row with the values of those columns. With no keys it writes what
/// [`write_table`] writes.
pub fn write_keyed_table<'a, R: Row + 'a>(
    dir: &Path,
    name: &str,
    keys: &[String],
    rows: impl IntoIterator<Item = (&'a [String], &'a R)>,
) -> Result<(), DirError> {
    write_atomic_with(dir, name, |tmp| {
        let mut w = table::TableWriter::keyed::<R>(File::create(tmp)?, keys)?;
        // The CSV writer refuses a row with another number of key values than `keys`.
        for (k, r) in rows {
            w.keyed_row(k, r)?;
        }
        w.into_inner()?.sync_all()
    })
}

/// A table written row by row (as a stream of rows comes, without holding them) to a
/// temporary name in its folder and renamed to its own name by [`StreamedTable::finish`], so
/// that the file is either absent, the old one, or the whole new table, as with
/// [`write_table`]. Dropped unfinished, it removes the temporary file.
#[derive(Debug)]
pub struct StreamedTable<R: Row> {
    path: PathBuf,
    tmp: PathBuf,
    file: Option<table::TableWriter<File>>,
    rows: PhantomData<R>,
}

impl<R: Row> StreamedTable<R> {
    /// Start `dir/name` (its header); creates `dir`.
    pub fn create(dir: &Path, name: &str) -> Result<Self, DirError> {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let tmp = tmp_path(dir, name);
        let file = File::create(&tmp)
            .and_then(table::TableWriter::new::<R>)
            .map_err(io(&tmp))?;
        Ok(Self {
            path: dir.join(name),
            tmp,
            file: Some(file),
            rows: PhantomData,
        })
    }

    /// Append a row (buffered).
    pub fn push(&mut self, row: &R) -> Result<(), DirError> {
        match &mut self.file {
            Some(f) => f.row(row).map_err(io(&self.path)),
            None => Ok(()),
        }
    }

    /// Flush, sync and rename the table to its name.
    pub fn finish(mut self) -> Result<(), DirError> {
        let Some(f) = self.file.take() else {
            return Ok(());
        };
        let done = f
            .into_inner()
            .and_then(|f| f.sync_all())
            .and_then(|()| std::fs::rename(&self.tmp, &self.path));
        if done.is_err() {
            let _ = std::fs::remove_file(&self.tmp);
        }
        done.map_err(io(&self.path))
    }
}

impl<R: Row> Drop for StreamedTable<R> {
    fn drop(&mut self) {
        if self.file.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// A table that grows while the run goes on: the header at creation, then one flushed line per
/// row. Writing is best effort: the run's results do not depend on these files, so the first
/// failure is reported once and the file is given up.
#[derive(Debug)]
pub struct LiveTable<R: Row> {
    name: &'static str,
    file: Option<table::TableWriter<File>>,
    rows: PhantomData<R>,
}

impl<R: Row> LiveTable<R> {
    /// Create (or replace) `dir/name` with its header.
    pub fn create(dir: &Path, name: &'static str) -> Result<Self, DirError> {
        let path = dir.join(name);
        let mut file = table::TableWriter::new::<R>(File::create(&path).map_err(io(&path))?)
            .map_err(io(&path))?;
        file.flush().map_err(io(&path))?;
        Ok(Self {
            name,
            file: Some(file),
            rows: PhantomData,
        })
    }

    /// Append a row. `Err` with a message the first time writing fails (the file is then given
    /// up and later rows are dropped).
    pub fn push(&mut self, row: &R) -> Result<(), String> {
        let Some(f) = &mut self.file else {
            return Ok(());
        };
        if let Err(e) = f.row(row).and_then(|()| f.flush()) {
            self.file = None;
            return Err(format!("cannot write {}: {e}; giving it up", self.name));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::process::Command;

    /// The folder of the small tmpfs [`claim_on_a_small_tmpfs`] runs on.
    const SMALL_TMPFS: &str = "FIMRH_TEST_SMALL_TMPFS";

    /// A streamed table is the table [`write_table`] writes of the same rows; one dropped
    /// unfinished leaves neither the table nor its temporary file.
    #[test]
    fn a_streamed_table_is_the_whole_table_or_nothing() {
        use fimrh_core::model::NodeParams;
        let d = scratch("streamed");
        let rows: Vec<EstimateRow> = (0..40)
            .map(|i| EstimateRow {
                step: i / 4,
                sensor: i % 4,
                params: NodeParams {
                    gamma: 5.0 + i as f64 / 7.0,
                    k: -20.0 - i as f64 / 3.0,
                    position: fimrh_core::nalgebra::Vector3::new(i as f64, -0.1, 1e-9),
                },
            })
            .collect();
        write_table(&d, "whole.csv", &rows).expect("whole");
        let mut t = StreamedTable::<EstimateRow>::create(&d, "streamed.csv").expect("create");
        for r in &rows {
            t.push(r).expect("push");
        }
        t.finish().expect("finish");
        let read = |n: &str| std::fs::read_to_string(d.join(n)).expect(n);
        assert_eq!(read("streamed.csv"), read("whole.csv"));
        let mut t = StreamedTable::<EstimateRow>::create(&d, "dropped.csv").expect("create");
        t.push(&rows[0]).expect("push");
        drop(t);
        let mut names: Vec<String> = std::fs::read_dir(&d)
            .expect("dir")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(names, ["streamed.csv", "whole.csv"]);
        let _ = std::fs::remove_dir_all(&d);
    }

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("fimrh-run-dir-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("scratch dir");
        d
    }

    /// A claim leaves the lock file and nothing else (its probe is removed), and removes the
    /// final files of an earlier run.
    #[test]
    fn a_claim_leaves_only_its_lock() {
        let d = scratch("claim");
        std::fs::write(d.join(TRAJECTORY), "old").expect("an earlier run's file");
        let c = claim(&d, &RUN_FILES).expect("claim");
        let names: Vec<String> = std::fs::read_dir(c.path())
            .expect("folder")
            .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, [LOCK_FILE]);
        let e = claim(&d, &RUN_FILES).expect_err("busy");
        assert!(matches!(e, OutError::Busy { .. }), "{e}");
        drop(c);
        let _ = std::fs::remove_dir_all(&d);
    }

    /// On a full filesystem, and on one with less room than the probe, the claim is refused
    /// with a message naming the folder and "no space left"; with room, it succeeds. Runs the
    /// test below in a private mount namespace (util-linux `unshare`, user namespaces) on a
    /// tmpfs of 256 KiB that only that namespace sees.
    #[test]
    fn a_full_filesystem_is_refused_by_the_claim() {
        let d = scratch("small-tmpfs");
        let exe = std::env::current_exe().expect("the test binary");
        let script = "mount -t tmpfs -o size=256k fimrh-test \"$1\" && exec \"$2\" --exact \
                      dir::tests::claim_on_a_small_tmpfs --ignored --test-threads=1";
        let o = Command::new("unshare")
            .args(["-rm", "sh", "-c", script, "_"])
            .arg(&d)
            .arg(&exe)
            .env(SMALL_TMPFS, &d)
            .output()
            .expect("unshare runs (the test needs util-linux's unshare)");
        let out = String::from_utf8_lossy(&o.stdout);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{out}\n{err}");
        assert!(
            out.contains("1 passed"),
            "the test in the namespace ran: {out}\n{err}"
        );
        let _ = std::fs::remove_dir_all(&d);
    }

    /// Fill `dir` (a tmpfs) up to `room` bytes free; returns the filler's path.
    fn fill(dir: &Path, room: usize) -> PathBuf {
        let path = dir.join("filler");
        let mut f = File::create(&path).expect("filler");
        let block = vec![1u8; 4096];
        loop {
            if let Err(e) = f.write_all(&block) {
                assert!(is_no_space(&e), "{e}");
                break;
            }
        }
        drop(f);
        // Give back `room` bytes (tmpfs counts whole pages of 4 KiB).
        let len = std::fs::metadata(&path).expect("filler").len();
        let f = std::fs::OpenOptions::new()
            .write(true)
            .open(&path)
            .expect("filler");
        f.set_len(len.saturating_sub(room as u64)).expect("shrink");
        path
    }

    /// Run by the test above, on its tmpfs; ignored elsewhere.
    #[test]
    #[ignore = "run by a_full_filesystem_is_refused_by_the_claim, on a tmpfs of its own"]
    fn claim_on_a_small_tmpfs() {
        let dir = PathBuf::from(std::env::var_os(SMALL_TMPFS).expect("the tmpfs's folder"));
        let out = dir.join("out");
        for room in [0, PROBE_BYTES / 2] {
            let filler = fill(&dir, room);
            // An empty file, and a few bytes, still fit: what the probe must not rely on.
            std::fs::write(dir.join("empty"), "").expect("an empty file fits");
            let e = claim(&out, &RUN_FILES).expect_err("a full filesystem");
            let text = e.to_string();
            assert!(matches!(e, OutError::NoSpace { .. }), "{text}");
            assert!(
                text.starts_with(&format!("--out {}: no space left", out.display())),
                "{text}"
            );
            assert!(!out.join(PROBE).exists(), "the probe was removed");
            std::fs::remove_file(filler).expect("remove the filler");
            std::fs::remove_file(dir.join("empty")).expect("remove");
        }
        let c = claim(&out, &RUN_FILES).expect("room for the probe");
        assert!(!out.join(PROBE).exists(), "the probe was removed");
        drop(c);
    }
}
