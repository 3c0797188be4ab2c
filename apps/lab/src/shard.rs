//! Sweeps across machines. `fimrh experiment --shard K/N` runs every N-th cell of a sweep (a
//! cell is one setup on one realization, in the order the sweep enumerates them) into a partial
//! folder: the result rows of its cells, the config it ran (`config.toml`) and a manifest
//! (`manifest.json`). [`read_set`] checks that a set of partial folders is one whole sweep, so
//! that a merge of their rows writes what a single host writes, and that each folder holds
//! what its shard wrote: the manifest records each result table's rows, bytes and SHA3-256,
//! and its own digest, and a table or manifest that differs (cut short, a row lost, edited) is
//! refused, naming the folder and the file. The digests guard against damage (a copy cut
//! short, a file edited by hand), not against a forger, who can recompute them.

use fimrh_core::config::Config;
use fimrh_run::dir::{write_atomic, DirError};
use serde::{Deserialize, Serialize};
use sha3::{Digest as _, Sha3_256};
use std::collections::HashMap;
use std::hash::Hash;
use std::path::{Path, PathBuf};

/// The manifest of a partial folder.
pub const MANIFEST: &str = "manifest.json";
/// The config a partial folder's runs used (seed and realizations resolved).
pub const CONFIG: &str = fimrh_run::dir::CONFIG;
/// The files a partial folder holds beside the result tables.
pub const FILES: [&str; 2] = [MANIFEST, CONFIG];

/// The most shards a sweep may be split into. `fimrh merge` is given every shard's folder on
/// its command line, and Linux's limit on a command line (`ARG_MAX`, commonly 2 MiB) holds
/// 10,000 paths of up to 200 bytes; it is also far more shards than the sweeps have cells (the
/// paper's experiment has 250), so a shard beyond them would run nothing.
pub const MAX_SHARDS: usize = 10_000;

/// Shard `k` of `n` (1 ≤ k ≤ n ≤ [`MAX_SHARDS`]): the cells i of a sweep with i mod n = k − 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    k: usize,
    n: usize,
}

impl Shard {
    /// Shard `k` of `n`; `None` unless 1 ≤ k ≤ n ≤ [`MAX_SHARDS`].
    pub fn new(k: usize, n: usize) -> Option<Self> {
        (n <= MAX_SHARDS && (1..=n).contains(&k)).then_some(Self { k, n })
    }

    /// Which shard (1-based).
    pub fn k(self) -> usize {
        self.k
    }

    /// How many shards.
    pub fn n(self) -> usize {
        self.n
    }

    /// The cells of a sweep of `total` cells that this shard holds.
    pub fn cells(self, total: usize) -> Vec<usize> {
        (self.k - 1..total).step_by(self.n).collect()
    }
}

impl std::str::FromStr for Shard {
    type Err = String;

    /// `K/N`, e.g. `2/8`. The message of a bad one quotes at most 40 characters of it.
    fn from_str(s: &str) -> Result<Self, String> {
        let shown: String = s.chars().take(40).collect();
        let shown = if shown.len() < s.len() {
            format!("{shown}…")
        } else {
            shown
        };
        let bad = || {
            format!(
                "must be K/N, shard K of N with 1 ≤ K ≤ N ≤ {MAX_SHARDS} (1/4, 2/4, 3/4, 4/4), \
                 got `{shown}`"
            )
        };
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let number = |t: &str| -> Result<u128, String> {
            let t = t.trim();
            if t.is_empty() || !t.bytes().all(|b| b.is_ascii_digit()) {
                return Err(bad());
            }
            // Digits beyond u128 are a number too, just too many shards.
            Ok(t.parse().unwrap_or(u128::MAX))
        };
        let (k, n) = (number(k)?, number(n)?);
        if n > MAX_SHARDS as u128 {
            return Err(format!(
                "must be K/N with N at most {MAX_SHARDS} shards (`fimrh merge` takes every \
                 shard's folder on one command line), got N = {}",
                if n == u128::MAX {
                    "a number beyond 2^128".to_string()
                } else {
                    n.to_string()
                }
            ));
        }
        let (Ok(k), Ok(n)) = (usize::try_from(k), usize::try_from(n)) else {
            return Err(bad());
        };
        Shard::new(k, n).ok_or_else(bad)
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.k, self.n)
    }
}

/// `manifest.json`: what a partial folder holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// The version of fimrh that wrote it.
    pub fimrh_version: String,
    /// [`config_hash`] of the folder's `config.toml`.
    pub config_hash: String,
    /// The config's seed.
    pub seed: u64,
    /// N: how many shards the sweep was split into.
    pub shards: usize,
    /// K: which of them this is (1-based).
    pub shard: usize,
    /// How many cells the whole sweep has.
    pub total_cells: usize,
    /// The cells this folder holds, by their index in the sweep's order.
    pub cells: Vec<usize>,
    /// Wall-clock seconds of this shard's runs.
    pub wall_seconds: f64,
    /// Threads its runs shared.
    pub threads: usize,
    /// The result tables the folder holds, each with its size and digest.
    pub files: Vec<FileDigest>,
    /// `sha3-256:` and the SHA3-256 of the manifest's own text with this field empty (`""`):
    /// a manifest changed after it was written is refused.
    pub digest: String,
}

/// A result table of a partial folder as its shard wrote it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileDigest {
    /// The file's name in the folder.
    pub name: String,
    /// Its rows: the lines after the header (no field of these tables holds a line end).
    pub rows: u64,
    /// Its length in bytes.
    pub bytes: u64,
    /// The SHA3-256 of its bytes, in hex.
    pub sha3_256: String,
}

impl FileDigest {
    /// The digest of `bytes`, a file named `name`.
    pub fn of(name: &str, bytes: &[u8]) -> Self {
        let lines = bytes.iter().filter(|&&b| b == b'\n').count() as u64;
        Self {
            name: name.to_string(),
            rows: lines.saturating_sub(1),
            bytes: bytes.len() as u64,
            sha3_256: sha3_hex(bytes),
        }
    }
}

/// SHA3-256 of `bytes`, in lower-case hex.
fn sha3_hex(bytes: &[u8]) -> String {
    Sha3_256::digest(bytes)
        .iter()
        .fold(String::with_capacity(64), |mut s, b| {
            use std::fmt::Write as _;
            let _ = write!(s, "{b:02x}");
            s
        })
}

/// The text of `manifest` with its [`Manifest::digest`] filled in.
fn manifest_text(manifest: &Manifest) -> Result<String, DirError> {
    let encode = |m: &Manifest| {
        serde_json::to_string_pretty(m)
            .map(|mut s| {
                s.push('\n');
                s
            })
            .map_err(|e| DirError::Encode {
                file: MANIFEST.to_string(),
                what: e.to_string(),
            })
    };
    let mut m = manifest.clone();
    m.digest = String::new();
    m.digest = format!("sha3-256:{}", sha3_hex(encode(&m)?.as_bytes()));
    encode(&m)
}

/// Check that `text`, a manifest that says `digest`, is the text that digest was made of: with
/// the digest's value emptied, its SHA3-256 is the digest.
fn manifest_intact(text: &str, digest: &str) -> bool {
    let quoted = format!("\"{digest}\"");
    digest.starts_with("sha3-256:")
        && text.matches(&quoted).count() == 1
        && format!(
            "sha3-256:{}",
            sha3_hex(text.replacen(&quoted, "\"\"", 1).as_bytes())
        ) == digest
}

/// A hash of a config's text: FNV-1a (64 bits) in hex, `fnv1a64:` first.
pub fn config_hash(text: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in text.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!("fnv1a64:{h:016x}")
}

/// The text a partial folder's `config.toml` holds for `config`.
pub(crate) fn config_text(config: &Config) -> Result<String, DirError> {
    toml::to_string(config).map_err(|e| DirError::Encode {
        file: CONFIG.to_string(),
        what: e.to_string(),
    })
}

/// Write a partial folder's `config.toml` and `manifest.json` (after its rows: `tables`, the
/// result tables it holds, are read back for their digests).
pub(crate) fn write_partial(
    out: &Path,
    config: &Config,
    shard: Shard,
    total_cells: usize,
    wall_seconds: f64,
    threads: usize,
    tables: &[&str],
) -> Result<(), DirError> {
    let text = config_text(config)?;
    let mut files = Vec::with_capacity(tables.len());
    for name in tables {
        let path = out.join(name);
        let bytes = std::fs::read(&path).map_err(|cause| DirError::Io { path, cause })?;
        files.push(FileDigest::of(name, &bytes));
    }
    let manifest = Manifest {
        fimrh_version: env!("CARGO_PKG_VERSION").to_string(),
        config_hash: config_hash(&text),
        seed: config.seed,
        shards: shard.n,
        shard: shard.k,
        total_cells,
        cells: shard.cells(total_cells),
        wall_seconds,
        threads,
        files,
        digest: String::new(),
    };
    let json = manifest_text(&manifest)?;
    write_atomic(out, CONFIG, &text)?;
    write_atomic(out, MANIFEST, &json)
}

/// Why partial folders cannot be merged. Every case is the input's fault (exit code 2).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MergeError {
    /// A folder or file cannot be read.
    #[error("cannot read {}: {cause}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        cause: std::io::Error,
    },
    /// A folder has no manifest: it was not written by `fimrh experiment --shard`.
    #[error(
        "{} is not a partial result folder: it has no {MANIFEST} (`fimrh experiment --shard K/N` writes one)",
        dir.display()
    )]
    NotAShard {
        /// The folder.
        dir: PathBuf,
    },
    /// A file does not hold what it should.
    #[error("{}: {what}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        what: String,
    },
    /// A result file of a partial folder cannot be read as rows.
    #[error("{}: {cause}", dir.display())]
    Rows {
        /// The partial folder.
        dir: PathBuf,
        /// The cause.
        cause: DirError,
    },
    /// The folders are not the shards of one sweep: different versions, seeds, configs or
    /// splits, or a shard missing or given twice.
    #[error("{0}")]
    Set(String),
}

impl MergeError {
    /// An [`Invalid`](MergeError::Invalid) file.
    pub(crate) fn invalid(path: PathBuf, what: impl Into<String>) -> Self {
        Self::Invalid {
            path,
            what: what.into(),
        }
    }
}

/// One partial folder of a set.
#[derive(Debug, Clone)]
pub(crate) struct Part {
    /// The folder.
    pub dir: PathBuf,
    /// Its manifest.
    pub manifest: Manifest,
}

/// Partial folders that together are one whole sweep.
#[derive(Debug, Clone)]
pub(crate) struct ShardSet {
    /// The config every part ran.
    pub config: Config,
    /// The parts, in shard order (1/N first).
    pub parts: Vec<Part>,
}

impl ShardSet {
    /// Check that every part holds the cells its shard of a sweep of `total` cells holds.
    pub(crate) fn check_cells(&self, total: usize) -> Result<(), MergeError> {
        for p in &self.parts {
            let m = &p.manifest;
            let expected = Shard {
                k: m.shard,
                n: m.shards,
            }
            .cells(total);
            if m.total_cells != total || m.cells != expected {
                return Err(MergeError::invalid(
                    p.dir.join(MANIFEST),
                    format!(
                        "shard {}/{} of this config's sweep of {total} cells holds cells {}, the manifest says {} of {} cells",
                        m.shard,
                        m.shards,
                        list(&expected),
                        list(&m.cells),
                        m.total_cells
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Each part's (wall seconds, threads), in shard order.
    pub(crate) fn walls(&self) -> Vec<(f64, usize)> {
        self.parts
            .iter()
            .map(|p| (p.manifest.wall_seconds, p.manifest.threads))
            .collect()
    }
}

/// `[0, 3, 6]`, shortened after 8 entries.
fn list(cells: &[usize]) -> String {
    let shown: Vec<String> = cells.iter().take(8).map(|c| c.to_string()).collect();
    let more = if cells.len() > 8 { ", …" } else { "" };
    format!("[{}{more}]", shown.join(", "))
}

fn read_text(path: &Path) -> Result<String, MergeError> {
    std::fs::read_to_string(path).map_err(|source| MergeError::Read {
        path: path.to_path_buf(),
        cause: source,
    })
}

/// Check that the result tables of the partial folder `dir` are those its manifest lists, as
/// its shard wrote them: their rows, bytes and SHA3-256.
fn check_files(dir: &Path, manifest: &Manifest) -> Result<(), MergeError> {
    for want in &manifest.files {
        let path = dir.join(&want.name);
        if Path::new(&want.name).file_name() != Some(std::ffi::OsStr::new(&want.name)) {
            return Err(MergeError::invalid(
                dir.join(MANIFEST),
                "it lists a file outside its folder",
            ));
        }
        let bytes = std::fs::read(&path).map_err(|source| MergeError::Read {
            path: path.clone(),
            cause: source,
        })?;
        let got = FileDigest::of(&want.name, &bytes);
        if (got.rows, got.bytes) != (want.rows, want.bytes) {
            return Err(MergeError::invalid(
                path,
                format!(
                    "holds {} row(s) in {} bytes, the manifest says {} row(s) in {} bytes: the \
                     file was cut short or changed after the shard was written",
                    got.rows, got.bytes, want.rows, want.bytes
                ),
            ));
        }
        if got.sha3_256 != want.sha3_256 {
            return Err(MergeError::invalid(
                path,
                "its SHA3-256 is not the manifest's: the file was changed after the shard was \
                 written",
            ));
        }
    }
    Ok(())
}

/// Read the manifests and configs of `dirs` and check that they are the shards of one sweep:
/// written by this version of fimrh, with one seed and one config, split alike, each shard
/// once, none missing, and each folder's manifest and result tables as its shard wrote them.
pub(crate) fn read_set(dirs: &[PathBuf]) -> Result<ShardSet, MergeError> {
    let mut parts = Vec::with_capacity(dirs.len());
    let mut texts = Vec::with_capacity(dirs.len());
    for dir in dirs {
        let path = dir.join(MANIFEST);
        if !path.exists() {
            return Err(MergeError::NotAShard { dir: dir.clone() });
        }
        let manifest_text = read_text(&path)?;
        let manifest: Manifest = serde_json::from_str(&manifest_text)
            .map_err(|e| MergeError::invalid(path.clone(), e.to_string()))?;
        if !manifest_intact(&manifest_text, &manifest.digest) {
            return Err(MergeError::invalid(
                path,
                "its digest is not that of its text: the manifest was changed after the shard \
                 was written",
            ));
        }
        if !(1..=MAX_SHARDS).contains(&manifest.shards) {
            return Err(MergeError::invalid(
                path,
                format!(
                    "it says {} shards: N must be in 1..={MAX_SHARDS}",
                    manifest.shards
                ),
            ));
        }
        let config_path = dir.join(CONFIG);
        let text = read_text(&config_path)?;
        if config_hash(&text) != manifest.config_hash {
            return Err(MergeError::invalid(
                config_path,
                format!(
                    "its hash {} is not the manifest's {}: the file was changed after the run",
                    config_hash(&text),
                    manifest.config_hash
                ),
            ));
        }
        check_files(dir, &manifest)?;
        parts.push(Part {
            dir: dir.clone(),
            manifest,
        });
        texts.push(text);
    }
    let Some(first) = parts.first().cloned() else {
        return Err(MergeError::Set("no partial folders to merge".into()));
    };
    let f = &first.manifest;
    let here = env!("CARGO_PKG_VERSION");
    for p in &parts {
        let m = &p.manifest;
        let (a, b) = (first.dir.display(), p.dir.display());
        if m.fimrh_version != here {
            return Err(MergeError::Set(format!(
                "{b} was written by fimrh {}, this is fimrh {here}: merge with the version that ran the shards",
                m.fimrh_version
            )));
        }
        if m.seed != f.seed {
            return Err(MergeError::Set(format!(
                "the shards ran different seeds: {a} seed {}, {b} seed {}",
                f.seed, m.seed
            )));
        }
        if m.config_hash != f.config_hash {
            return Err(MergeError::Set(format!(
                "the shards ran different configs: {a} ({}) and {b} ({}) differ in config.toml",
                f.config_hash, m.config_hash
            )));
        }
        let names = |m: &Manifest| m.files.iter().map(|f| f.name.clone()).collect::<Vec<_>>();
        if names(m) != names(f) {
            return Err(MergeError::Set(format!(
                "the shards hold different result tables: {a} holds {}, {b} holds {}",
                names(f).join(", "),
                names(m).join(", ")
            )));
        }
        if m.shards != f.shards {
            return Err(MergeError::Set(format!(
                "the shards split the sweep differently: {a} is shard {}/{}, {b} is {}/{}",
                f.shard, f.shards, m.shard, m.shards
            )));
        }
    }
    let n = f.shards;
    let mut by_shard: Vec<Option<&Part>> = vec![None; n];
    for p in &parts {
        let k = p.manifest.shard;
        let Some(slot) = k.checked_sub(1).and_then(|i| by_shard.get_mut(i)) else {
            return Err(MergeError::invalid(
                p.dir.join(MANIFEST),
                format!("shard {k} of {n}: K must be in 1..={n}"),
            ));
        };
        if let Some(other) = slot {
            return Err(MergeError::Set(format!(
                "shard {k}/{n} is given twice: {} and {}",
                other.dir.display(),
                p.dir.display()
            )));
        }
        *slot = Some(p);
    }
    let missing: Vec<usize> = (1..=n).filter(|&k| by_shard[k - 1].is_none()).collect();
    if !missing.is_empty() {
        let shown: Vec<String> = missing.iter().take(8).map(|k| format!("{k}/{n}")).collect();
        let more = match missing.len() {
            m if m > 8 => format!(" and {} more", m - 8),
            _ => String::new(),
        };
        return Err(MergeError::Set(format!(
            "shard(s) {}{more} missing: a merge needs all {n} shards of the sweep, got {}",
            shown.join(", "),
            parts.len()
        )));
    }
    let config = Config::from_toml(&texts[0]).map_err(|e| {
        MergeError::invalid(first.dir.join(CONFIG), format!("not a valid config: {e}"))
    })?;
    let mut ordered: Vec<Part> = by_shard.into_iter().flatten().cloned().collect();
    ordered.sort_by_key(|p| p.manifest.shard);
    Ok(ShardSet {
        config,
        parts: ordered,
    })
}

/// Take the rows of one run (`key`, named `run` in the error) of `file` from `groups`, checking
/// that their `index` counts 0, 1, 2, … (what both sweeps' readers of a partial folder need).
pub(crate) fn take_numbered<K: Eq + Hash, R>(
    folder: &Path,
    file: &str,
    groups: &mut HashMap<K, Vec<R>>,
    key: &K,
    run: &str,
    index: impl Fn(&R) -> usize,
) -> Result<Vec<R>, MergeError> {
    let rows = groups.remove(key).unwrap_or_default();
    if rows.iter().enumerate().any(|(i, r)| index(r) != i) {
        return Err(MergeError::invalid(
            folder.join(file),
            format!("the rows of {run} are not numbered 0, 1, 2, … in order"),
        ));
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_are_disjoint_and_cover_the_sweep() {
        let total = 11;
        let mut all: Vec<usize> = (1..=3)
            .flat_map(|k| Shard::new(k, 3).map_or(vec![], |s| s.cells(total)))
            .collect();
        assert_eq!(
            Shard::new(2, 3).map(|s| s.cells(total)),
            Some(vec![1, 4, 7, 10])
        );
        all.sort_unstable();
        assert_eq!(all, (0..total).collect::<Vec<_>>());
        assert_eq!(Shard::new(5, 5).map(|s| s.cells(3)), Some(vec![]));
    }

    #[test]
    fn shards_are_written_k_of_n() {
        assert_eq!("2/8".parse::<Shard>(), Ok(Shard { k: 2, n: 8 }));
        assert_eq!(
            "1/1".parse::<Shard>().map(|s| s.to_string()),
            Ok("1/1".into())
        );
        for bad in ["0/3", "4/3", "3", "a/3", "1/0", "-1/3", ""] {
            let e = bad.parse::<Shard>().expect_err(bad);
            assert!(e.contains("K/N"), "{bad}: {e}");
        }
    }

    /// N is bounded, however it is written, and the message stays short.
    #[test]
    fn too_many_shards_are_refused_with_a_short_message() {
        assert_eq!("10000/10000".parse::<Shard>().map(Shard::n), Ok(MAX_SHARDS));
        let huge = format!("1/{}", "9".repeat(300));
        for bad in [
            "1/10001",
            "1/10000000",
            "1/1000000000",
            "1/18446744073709551615",
            "1/18446744073709551616",
            huge.as_str(),
        ] {
            let e = bad.parse::<Shard>().expect_err(bad);
            assert!(
                e.contains("K/N") && e.contains("at most 10000"),
                "{bad}: {e}"
            );
            assert!(e.len() < 200, "{bad}: {} bytes: {e}", e.len());
        }
        let e = format!("{}/3", "7".repeat(300))
            .parse::<Shard>()
            .expect_err("K > N");
        assert!(e.len() < 200, "{e}");
    }

    /// A partial folder of shard `k` of `n` (one table, `t.csv`) in a fresh folder `name`.
    fn part(name: &str, k: usize, n: usize) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("fimrh-lab-shard-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("folder");
        std::fs::write(dir.join("t.csv"), "a,b\n1,2\n3,4\n").expect("table");
        let shard = Shard::new(k, n).expect("shard");
        write_partial(&dir, &Config::paper(), shard, n, 1.5, 1, &["t.csv"]).expect("write");
        dir
    }

    /// The manifest records the table's rows, bytes and SHA3-256 (the digest of its bytes
    /// computed apart, by Python's `hashlib.sha3_256`), and its own digest; a part whose table or
    /// manifest changed is refused, naming the file.
    #[test]
    fn a_part_that_is_not_as_written_is_refused() {
        let dir = part("digests", 1, 1);
        let text = std::fs::read_to_string(dir.join(MANIFEST)).expect("manifest");
        let m: Manifest = serde_json::from_str(&text).expect("json");
        assert_eq!(
            m.files,
            [FileDigest {
                name: "t.csv".into(),
                rows: 2,
                bytes: 12,
                sha3_256: "5d4f12ba1183a391f9053c497425c97dbc8b78b7ada9d3b1eac6da2b3448b27c".into(),
            }]
        );
        assert!(manifest_intact(&text, &m.digest));
        read_set(std::slice::from_ref(&dir)).expect("an intact part");
        let refused = |what: &str, edit: &dyn Fn(&Path)| {
            let d = part(what, 1, 1);
            edit(&d);
            let e = read_set(std::slice::from_ref(&d))
                .expect_err(what)
                .to_string();
            let _ = std::fs::remove_dir_all(&d);
            e
        };
        let e = refused("cut", &|d| {
            std::fs::write(d.join("t.csv"), "a,b\n1,2\n3,").expect("cut");
        });
        assert!(
            e.contains("t.csv: holds 1 row(s) in 10 bytes, the manifest says 2 row(s) in 12"),
            "{e}"
        );
        let e = refused("a-row-lost", &|d| {
            std::fs::write(d.join("t.csv"), "a,b\n1,2\n").expect("row lost");
        });
        assert!(e.contains("t.csv: holds 1 row(s) in 8 bytes"), "{e}");
        let e = refused("edited", &|d| {
            std::fs::write(d.join("t.csv"), "a,b\n1,2\n3,5\n").expect("edit");
        });
        assert!(
            e.contains("t.csv: its SHA3-256 is not the manifest's"),
            "{e}"
        );
        let e = refused("manifest-edited", &|d| {
            let t = std::fs::read_to_string(d.join(MANIFEST)).expect("manifest");
            std::fs::write(
                d.join(MANIFEST),
                t.replacen("\"rows\": 2", "\"rows\": 3", 1),
            )
            .expect("edit");
        });
        assert!(
            e.contains("manifest.json: its digest is not that of its text"),
            "{e}"
        );
        let e = refused("table-gone", &|d| {
            std::fs::remove_file(d.join("t.csv")).expect("remove");
        });
        assert!(e.contains("cannot read") && e.contains("t.csv"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A manifest (with a digest of its own) that says too many shards is refused, and the
    /// list of missing shards is cut short.
    #[test]
    fn a_manifest_of_too_many_shards_is_refused_shortly() {
        let dir = part("many", 1, MAX_SHARDS);
        let e = read_set(std::slice::from_ref(&dir))
            .expect_err("missing")
            .to_string();
        assert!(e.contains("shard(s) 2/10000, 3/10000,"), "{e}");
        assert!(e.contains("and 9991 more missing"), "{e}");
        assert!(e.len() < 300, "{} bytes: {e}", e.len());
        // N beyond the bound, as a manifest could say it (its digest made for that text).
        let path = dir.join(MANIFEST);
        let mut m: Manifest =
            serde_json::from_str(&std::fs::read_to_string(&path).expect("manifest")).expect("json");
        m.shards = usize::MAX;
        std::fs::write(&path, manifest_text(&m).expect("text")).expect("write");
        let e = read_set(std::slice::from_ref(&dir))
            .expect_err("too many")
            .to_string();
        assert!(e.contains("N must be in 1..=10000"), "{e}");
        assert!(e.len() < 300, "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// FNV-1a's published test vectors.
    #[test]
    fn the_config_hash_is_fnv_1a() {
        assert_eq!(config_hash(""), "fnv1a64:cbf29ce484222325");
        assert_eq!(config_hash("a"), "fnv1a64:af63dc4c8601ec8c");
        assert_eq!(config_hash("foobar"), "fnv1a64:85944171f73967e8");
    }
}
