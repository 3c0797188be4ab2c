//! Sweeps across machines. `fimrh experiment --shard K/N` runs every N-th cell of a sweep (a
//! cell is one setup on one realization, in the order the sweep enumerates them) into a partial
//! folder: the result rows of its cells, the config it ran (`config.toml`) and a manifest
//! (`manifest.json`). [`read_set`] checks that a set of partial folders is one whole sweep, so
//! that a merge of their rows writes what a single host writes.

use fimrh_core::config::Config;
use fimrh_run::dir::{write_atomic, DirError};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::hash::Hash;
use std::path::{Path, PathBuf};

/// The manifest of a partial folder.
pub const MANIFEST: &str = "manifest.json";
/// The config a partial folder's runs used (seed and realizations resolved).
pub const CONFIG: &str = fimrh_run::dir::CONFIG;
/// The files a partial folder holds beside the result tables.
pub const FILES: [&str; 2] = [MANIFEST, CONFIG];

/// Shard `k` of `n` (1 ≤ k ≤ n): the cells i of a sweep with i mod n = k − 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    k: usize,
    n: usize,
}

impl Shard {
    /// Shard `k` of `n`; `None` unless 1 ≤ k ≤ n.
    pub fn new(k: usize, n: usize) -> Option<Self> {
        (1..=n).contains(&k).then_some(Self { k, n })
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

    /// `K/N`, e.g. `2/8`.
    fn from_str(s: &str) -> Result<Self, String> {
        let bad =
            || format!("must be K/N, shard K of N with 1 ≤ K ≤ N (1/4, 2/4, 3/4, 4/4), got `{s}`");
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let (k, n) = (
            k.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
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

/// Write a partial folder's `config.toml` and `manifest.json` (after its rows).
pub(crate) fn write_partial(
    out: &Path,
    config: &Config,
    shard: Shard,
    total_cells: usize,
    wall_seconds: f64,
    threads: usize,
) -> Result<(), DirError> {
    let text = config_text(config)?;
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
    };
    let mut json = serde_json::to_string_pretty(&manifest).map_err(|e| DirError::Encode {
        file: MANIFEST.to_string(),
        what: e.to_string(),
    })?;
    json.push('\n');
    write_atomic(out, CONFIG, &text)?;
    write_atomic(out, MANIFEST, &json)
}

/// Why partial folders cannot be merged. Every case is the input's fault (exit code 2).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MergeError {
    /// A folder or file cannot be read.
    #[error("cannot read {}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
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
    #[error("{}: {source}", dir.display())]
    Rows {
        /// The partial folder.
        dir: PathBuf,
        /// The cause.
        source: DirError,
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
        source,
    })
}

/// Read the manifests and configs of `dirs` and check that they are the shards of one sweep:
/// written by this version of fimrh, with one seed and one config, split alike, each shard
/// once, none missing.
pub(crate) fn read_set(dirs: &[PathBuf]) -> Result<ShardSet, MergeError> {
    let mut parts = Vec::with_capacity(dirs.len());
    let mut texts = Vec::with_capacity(dirs.len());
    for dir in dirs {
        let path = dir.join(MANIFEST);
        if !path.exists() {
            return Err(MergeError::NotAShard { dir: dir.clone() });
        }
        let manifest: Manifest = serde_json::from_str(&read_text(&path)?)
            .map_err(|e| MergeError::invalid(path.clone(), e.to_string()))?;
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
    let missing: Vec<String> = (1..=n)
        .filter(|&k| by_shard[k - 1].is_none())
        .map(|k| format!("{k}/{n}"))
        .collect();
    if !missing.is_empty() {
        return Err(MergeError::Set(format!(
            "shard(s) {} missing: a merge needs all {n} shards of the sweep, got {}",
            missing.join(", "),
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

    /// FNV-1a's published test vectors.
    #[test]
    fn the_config_hash_is_fnv_1a() {
        assert_eq!(config_hash(""), "fnv1a64:cbf29ce484222325");
        assert_eq!(config_hash("a"), "fnv1a64:af63dc4c8601ec8c");
        assert_eq!(config_hash("foobar"), "fnv1a64:85944171f73967e8");
    }
}
