//! `[runtime]`: how `fimrh run` runs its processes. `sim` and `experiment` ignore it.
//!
//! Every key has a default, so a config without the section runs as before. Command-line flags
//! override the section; the run folder's `config.toml` records the values a run used, and the
//! launcher starts every process from that one file.

use super::{invalid, ConfigError};
use serde::{Deserialize, Serialize};

/// Most planner worker processes a run may have (the runtime's services are sized for them, with
/// room for restarts).
pub const MAX_WORKERS: usize = 32;
/// Most threads a worker may run: more than this many can only wait for the cores.
pub const MAX_WORKER_THREADS: usize = 256;
/// Longest silence from a peer a process may be told to wait for (one year, in seconds).
pub const MAX_TIMEOUT_S: f64 = 365.0 * 24.0 * 3600.0;

/// How a receiver waits for its next message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Wait {
    /// `fimrh run` picks [`Wait::Spin`] or [`Wait::Event`] at start from the CPUs that are free
    /// (fimrh-launch's `choose_wait`), and writes its choice into the run folder's
    /// `config.toml`, so every process of the run waits the same way. A process started by hand
    /// with `auto` waits as with [`Wait::Event`].
    #[default]
    Auto,
    /// Poll, yielding the CPU between polls; block after a while without messages.
    Spin,
    /// Block on the paired event service: no CPU while idle.
    Event,
}

impl Wait {
    /// The name in configs and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Wait::Auto => "auto",
            Wait::Spin => "spin",
            Wait::Event => "event",
        }
    }

    /// How a receiver waits with this setting: [`Wait::Auto`] not resolved by a launcher waits
    /// as [`Wait::Event`] (it spends no CPU while idle, whatever else runs).
    pub fn concrete(self) -> Wait {
        match self {
            Wait::Auto | Wait::Event => Wait::Event,
            Wait::Spin => Wait::Spin,
        }
    }
}

impl std::str::FromStr for Wait {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [Wait::Auto, Wait::Spin, Wait::Event]
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| format!("unknown wait mode `{s}`, expected `auto`, `spin` or `event`"))
    }
}

/// What the planner coordinator does when no worker is alive in the middle of a search.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NoWorkers {
    /// Search the remaining subtrees itself (the result is the same).
    #[default]
    Search,
    /// Stop the run with a message naming the step.
    Stop,
}

impl NoWorkers {
    /// The name in configs and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            NoWorkers::Search => "search",
            NoWorkers::Stop => "stop",
        }
    }
}

impl std::str::FromStr for NoWorkers {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [NoWorkers::Search, NoWorkers::Stop]
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| format!("unknown policy `{s}`, expected `search` or `stop`"))
    }
}

/// The CPU of the main threads of the world, the estimator and the coordinator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PipelineCpu {
    /// The first CPU the process may use with `wait = "event"`, none with `"spin"`.
    #[default]
    Auto,
    /// Not pinned.
    None,
    /// This CPU.
    Cpu(usize),
}

impl PipelineCpu {
    /// The CPU to pin to, given the wait mode and the CPUs this process may use.
    pub fn resolve(self, wait: Wait, allowed: &[usize]) -> Option<usize> {
        match self {
            PipelineCpu::None => None,
            PipelineCpu::Cpu(c) => Some(c),
            PipelineCpu::Auto => match wait.concrete() {
                Wait::Spin => None,
                Wait::Auto | Wait::Event => allowed.first().copied(),
            },
        }
    }
}

impl std::fmt::Display for PipelineCpu {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PipelineCpu::Auto => f.write_str("auto"),
            PipelineCpu::None => f.write_str("none"),
            PipelineCpu::Cpu(c) => write!(f, "{c}"),
        }
    }
}

impl std::str::FromStr for PipelineCpu {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "auto" => Ok(PipelineCpu::Auto),
            "none" => Ok(PipelineCpu::None),
            n => n
                .parse()
                .map(PipelineCpu::Cpu)
                .map_err(|_| format!("must be a CPU number, `auto` or `none`, got `{n}`")),
        }
    }
}

impl Serialize for PipelineCpu {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            PipelineCpu::Cpu(c) => s.serialize_u64(*c as u64),
            other => s.serialize_str(&other.to_string()),
        }
    }
}

impl<'de> Deserialize<'de> for PipelineCpu {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = PipelineCpu;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(r#""auto", "none" or a CPU number"#)
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<PipelineCpu, E> {
                match v {
                    "auto" => Ok(PipelineCpu::Auto),
                    "none" => Ok(PipelineCpu::None),
                    _ => Err(E::invalid_value(serde::de::Unexpected::Str(v), &self)),
                }
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<PipelineCpu, E> {
                usize::try_from(v)
                    .map(PipelineCpu::Cpu)
                    .map_err(|_| E::invalid_value(serde::de::Unexpected::Signed(v), &self))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<PipelineCpu, E> {
                usize::try_from(v)
                    .map(PipelineCpu::Cpu)
                    .map_err(|_| E::invalid_value(serde::de::Unexpected::Unsigned(v), &self))
            }
        }
        d.deserialize_any(V)
    }
}

/// Who takes a role of a run (`runtime.world`, `runtime.planner`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RoleHost {
    /// `fimrh run` starts the role's process(es).
    #[default]
    Process,
    /// `fimrh run` starts everything else and waits for another program to take the role (a
    /// process whose iceoryx2 node has the role's name, see docs/protocol.md).
    External,
}

impl RoleHost {
    /// The name in configs and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            RoleHost::Process => "process",
            RoleHost::External => "external",
        }
    }
}

impl std::str::FromStr for RoleHost {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [RoleHost::Process, RoleHost::External]
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| format!("unknown value `{s}`, expected `process` or `external`"))
    }
}

/// `[runtime]`: the settings of `fimrh run` and its processes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RuntimeConfig {
    /// How receivers wait.
    pub wait: Wait,
    /// Seconds of silence from a peer after which a process gives up.
    pub timeout_s: f64,
    /// Planner worker processes (0: the coordinator plans in place).
    pub workers: usize,
    /// Threads inside each worker.
    pub worker_threads: usize,
    /// Restart a planner worker that dies.
    pub restart_workers: bool,
    /// Restart the estimator if it dies (it recovers from the run's measurement log).
    pub restart_estimator: bool,
    /// What the coordinator does when no worker is alive in the middle of a search.
    pub on_no_workers: NoWorkers,
    /// The CPU of the pipeline's main threads.
    pub pipeline_cpu: PipelineCpu,
    /// With `wait = "spin"`, run worker k on the k-th CPU the launcher may use.
    pub pin_workers: bool,
    /// Run thread k of the estimator's and the coordinator's thread pools on the k-th CPU.
    pub pin_pool: bool,
    /// Who takes the world's role: `fimrh run`'s own process, or an external program.
    pub world: RoleHost,
    /// Who takes the planner's role (the coordinator and its workers).
    pub planner: RoleHost,
}

impl Default for RuntimeConfig {
    fn default() -> Self {
        Self {
            wait: Wait::Auto,
            timeout_s: 60.0,
            workers: 2,
            worker_threads: 1,
            restart_workers: true,
            restart_estimator: true,
            on_no_workers: NoWorkers::Search,
            pipeline_cpu: PipelineCpu::Auto,
            pin_workers: true,
            pin_pool: true,
            world: RoleHost::Process,
            planner: RoleHost::Process,
        }
    }
}

impl RuntimeConfig {
    /// The timeout as a duration (valid once [`RuntimeConfig::validate`] passed).
    pub fn timeout(&self) -> std::time::Duration {
        std::time::Duration::try_from_secs_f64(self.timeout_s)
            .unwrap_or(std::time::Duration::from_secs(60))
    }

    /// Check every value against its allowed range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let mut out = Vec::new();
        if !(self.timeout_s.is_finite() && self.timeout_s > 0.0 && self.timeout_s <= MAX_TIMEOUT_S)
        {
            out.push(invalid(
                "runtime.timeout_s",
                format!(
                    "must be a positive number of seconds up to {MAX_TIMEOUT_S} (a year), got {}",
                    self.timeout_s
                ),
            ));
        }
        if self.workers > MAX_WORKERS {
            out.push(invalid(
                "runtime.workers",
                format!(
                    "must be at most {MAX_WORKERS} (the services of a run are sized for that \
                     many workers), got {}",
                    self.workers
                ),
            ));
        }
        if self.worker_threads == 0 || self.worker_threads > MAX_WORKER_THREADS {
            out.push(invalid(
                "runtime.worker_threads",
                format!(
                    "must be in 1..={MAX_WORKER_THREADS}, got {}",
                    self.worker_threads
                ),
            ));
        }
        super::all_of(out)
    }
}
