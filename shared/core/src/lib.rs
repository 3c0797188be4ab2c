//! fimrh-core: the pure numerical core of fimrh — the path-loss model, Fisher information and its
//! costs, the maximum-likelihood estimator, the receding-horizon planners, random scenarios and
//! the in-process closed loop. No IPC and no logging backend live here.

pub mod belief;
pub mod closed_loop;
pub mod config;
pub mod estimate;
pub mod fisher;
pub mod isa;
pub mod model;
pub mod packed;
pub mod plan;
pub mod problem_file;
pub mod scenario;
pub mod settings;
pub mod stats;
pub mod team;
pub use nalgebra;
