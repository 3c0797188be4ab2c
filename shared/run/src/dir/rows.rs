//! The row types of the run folder's CSV files.

use super::table::{Fields, Record, Row};
use super::DirError;
use fimrh_core::closed_loop::TrajectoryPoint;
use fimrh_core::model::{NodeParams, Sensor};
use fimrh_core::nalgebra::Vector3;

/// `trajectory.csv`: `step,agent,x,y,z`, one row per measurement.
impl Row for TrajectoryPoint {
    const COLUMNS: &'static [&'static str] = &["step", "agent", "x", "y", "z"];

    fn write(&self, f: &mut Fields<'_>) {
        let p = &self.position;
        f.push(self.step)
            .push(self.agent)
            .push(p.x)
            .push(p.y)
            .push(p.z);
    }

    fn read(r: &Record<'_>) -> Result<Self, DirError> {
        Ok(Self {
            step: r.get(0)?,
            agent: r.get(1)?,
            position: Vector3::new(r.get(2)?, r.get(3)?, r.get(4)?),
        })
    }
}

/// `estimates.csv`: `step,sensor,gamma,k,x,y,z`, the estimate of each sensor after each step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimateRow {
    /// Step (0-based).
    pub step: usize,
    /// Sensor index.
    pub sensor: usize,
    /// θ̂ of the sensor after the step.
    pub params: NodeParams,
}

impl EstimateRow {
    /// The rows of estimates after each step, by step then sensor.
    pub fn of(estimates: &[Vec<NodeParams>]) -> Vec<Self> {
        estimates
            .iter()
            .enumerate()
            .flat_map(|(step, est)| {
                est.iter().enumerate().map(move |(sensor, &params)| Self {
                    step,
                    sensor,
                    params,
                })
            })
            .collect()
    }
}

impl Row for EstimateRow {
    const COLUMNS: &'static [&'static str] = &["step", "sensor", "gamma", "k", "x", "y", "z"];

    fn write(&self, f: &mut Fields<'_>) {
        let p = &self.params;
        f.push(self.step)
            .push(self.sensor)
            .push(p.gamma)
            .push(p.k)
            .push(p.position.x)
            .push(p.position.y)
            .push(p.position.z);
    }

    fn read(r: &Record<'_>) -> Result<Self, DirError> {
        Ok(Self {
            step: r.get(0)?,
            sensor: r.get(1)?,
            params: NodeParams {
                gamma: r.get(2)?,
                k: r.get(3)?,
                position: Vector3::new(r.get(4)?, r.get(5)?, r.get(6)?),
            },
        })
    }
}

/// `truth.csv`: `sensor,gamma,k,x,y,z,noise_var`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthRow {
    /// Sensor index.
    pub sensor: usize,
    /// The true sensor.
    pub truth: Sensor,
}

impl TruthRow {
    /// The rows of the true sensors.
    pub fn of(sensors: &[Sensor]) -> Vec<Self> {
        sensors
            .iter()
            .enumerate()
            .map(|(sensor, &truth)| Self { sensor, truth })
            .collect()
    }
}

impl Row for TruthRow {
    const COLUMNS: &'static [&'static str] = &["sensor", "gamma", "k", "x", "y", "z", "noise_var"];

    fn write(&self, f: &mut Fields<'_>) {
        let p = &self.truth.params;
        f.push(self.sensor)
            .push(p.gamma)
            .push(p.k)
            .push(p.position.x)
            .push(p.position.y)
            .push(p.position.z)
            .push(self.truth.noise_var);
    }

    fn read(r: &Record<'_>) -> Result<Self, DirError> {
        Ok(Self {
            sensor: r.get(0)?,
            truth: Sensor {
                params: NodeParams {
                    gamma: r.get(1)?,
                    k: r.get(2)?,
                    position: Vector3::new(r.get(3)?, r.get(4)?, r.get(5)?),
                },
                noise_var: r.get(6)?,
            },
        })
    }
}

/// `world.csv`: per step, seconds from the first measurement sent to the last move received,
/// and the latency of that move (send to receipt).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldRow {
    /// Step (0-based).
    pub step: usize,
    /// The step's wall time on the world's clock.
    pub seconds: f64,
    /// The last move's latency, if it was stamped.
    pub move_latency: Option<f64>,
}

impl Row for WorldRow {
    const COLUMNS: &'static [&'static str] = &["step", "seconds", "move_latency"];

    fn write(&self, f: &mut Fields<'_>) {
        f.push(self.step).push(self.seconds).opt(self.move_latency);
    }

    fn read(r: &Record<'_>) -> Result<Self, DirError> {
        Ok(Self {
            step: r.get(0)?,
            seconds: r.get(1)?,
            move_latency: r.opt(2)?,
        })
    }
}

/// `estimator.csv`: per step, tr F⁻¹ at the estimate, the update's seconds, the latency of the
/// measurement that completed the step (empty for a step replayed from the log), and the
/// sensors whose fit stopped at the iteration cap.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorRow {
    /// Step (0-based).
    pub step: usize,
    /// tr(F⁻¹) at θ̂.
    pub cost: f64,
    /// Seconds the update took.
    pub seconds: f64,
    /// Latency of the step's last measurement.
    pub measurement_latency: Option<f64>,
    /// Sensors whose fit stopped at the iteration cap.
    pub capped: usize,
}

impl Row for EstimatorRow {
    const COLUMNS: &'static [&'static str] =
        &["step", "cost", "seconds", "measurement_latency", "capped"];

    fn write(&self, f: &mut Fields<'_>) {
        f.push(self.step)
            .push(self.cost)
            .push(self.seconds)
            .opt(self.measurement_latency)
            .push(self.capped);
    }

    fn read(r: &Record<'_>) -> Result<Self, DirError> {
        Ok(Self {
            step: r.get(0)?,
            cost: r.get(1)?,
            seconds: r.get(2)?,
            measurement_latency: r.opt(3)?,
            capped: r.get(4)?,
        })
    }
}

/// `planner.csv`: per planning step and agent, the plan's cost and search counts; the step's
/// planning seconds and the estimate's latency on agent 0's row (0 and empty on the others).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannerRow {
    /// Step (0-based) whose estimate the plan starts from.
    pub step: usize,
    /// Agent index.
    pub agent: usize,
    /// Planning seconds of the whole step (agent 0's row).
    pub seconds: f64,
    /// J of the agent's plan.
    pub cost: f64,
    /// Leaves evaluated.
    pub leaves: u64,
    /// Leaves skipped by branch and bound.
    pub leaves_skipped: u64,
    /// Subtrees pruned.
    pub subtrees_pruned: u64,
    /// The estimate's latency (agent 0's row).
    pub estimate_latency: Option<f64>,
    /// With a deadline that stopped the search: its certified gap (the optimum is at most this
    /// much below `cost`).
    pub gap: Option<f64>,
    /// The team's chosen plans' cost (the planner's cost of the shared information plus what
    /// the plans add) at the step's estimate (agent 0's row).
    pub cost_at_estimate: Option<f64>,
    /// The same plans' cost at the true parameters and the information there, where the
    /// planner knows the truth (a world that fimrh runs; agent 0's row).
    pub cost_at_truth: Option<f64>,
}

impl Row for PlannerRow {
    const COLUMNS: &'static [&'static str] = &[
        "step",
        "agent",
        "seconds",
        "cost",
        "leaves",
        "leaves_skipped",
        "subtrees_pruned",
        "estimate_latency",
        "gap",
        "cost_at_estimate",
        "cost_at_truth",
    ];
    const OPTIONAL: &'static [&'static str] = &["gap", "cost_at_estimate", "cost_at_truth"];

    fn write(&self, f: &mut Fields<'_>) {
        f.push(self.step)
            .push(self.agent)
            .push(self.seconds)
            .push(self.cost)
            .push(self.leaves)
            .push(self.leaves_skipped)
            .push(self.subtrees_pruned)
            .opt(self.estimate_latency)
            .opt(self.gap)
            .opt(self.cost_at_estimate)
            .opt(self.cost_at_truth);
    }

    fn read(r: &Record<'_>) -> Result<Self, DirError> {
        Ok(Self {
            step: r.get(0)?,
            agent: r.get(1)?,
            seconds: r.get(2)?,
            cost: r.get(3)?,
            leaves: r.get(4)?,
            leaves_skipped: r.get(5)?,
            subtrees_pruned: r.get(6)?,
            estimate_latency: r.opt(7)?,
            gap: r.opt(8)?,
            cost_at_estimate: r.opt(9)?,
            cost_at_truth: r.opt(10)?,
        })
    }
}

/// `events.csv`: `seconds,role,pid,event`, seconds since the launcher started its first process.
#[derive(Debug, Clone, PartialEq)]
pub struct EventRow {
    /// Seconds since the first process started (written to the millisecond).
    pub seconds: f64,
    /// The process's role.
    pub role: String,
    /// Its pid.
    pub pid: u32,
    /// What happened (`started`, `exited (…)`, `restarted (…)`).
    pub event: String,
}

impl Row for EventRow {
    const COLUMNS: &'static [&'static str] = &["seconds", "role", "pid", "event"];

    fn write(&self, f: &mut Fields<'_>) {
        f.push(format_args!("{:.3}", self.seconds))
            .push(&self.role)
            .push(self.pid)
            .push(&self.event);
    }

    fn read(r: &Record<'_>) -> Result<Self, DirError> {
        Ok(Self {
            seconds: r.get(0)?,
            role: r.text(1)?,
            pid: r.get(2)?,
            event: r.text(3)?,
        })
    }
}

/// `resources.csv`: `seconds,role,pid,rss_kib,cpu_seconds`, sampled each second.
#[derive(Debug, Clone, PartialEq)]
pub struct ResourceRow {
    /// Seconds since the first process started (to the millisecond).
    pub seconds: f64,
    /// The process's role.
    pub role: String,
    /// Its pid.
    pub pid: u32,
    /// Resident memory (KiB).
    pub rss_kib: u64,
    /// CPU seconds, user and system (to the hundredth).
    pub cpu_seconds: f64,
}

impl Row for ResourceRow {
    const COLUMNS: &'static [&'static str] = &["seconds", "role", "pid", "rss_kib", "cpu_seconds"];

    fn write(&self, f: &mut Fields<'_>) {
        f.push(format_args!("{:.3}", self.seconds))
            .push(&self.role)
            .push(self.pid)
            .push(self.rss_kib)
            .push(format_args!("{:.2}", self.cpu_seconds));
    }

    fn read(r: &Record<'_>) -> Result<Self, DirError> {
        Ok(Self {
            seconds: r.get(0)?,
            role: r.text(1)?,
            pid: r.get(2)?,
            rss_kib: r.get(3)?,
            cpu_seconds: r.get(4)?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dir::{parse, table};

    #[test]
    fn every_row_type_reads_back_what_it_wrote() {
        let p = NodeParams {
            gamma: 7.25,
            k: -1.0 / 3.0,
            position: Vector3::new(1e-300, -0.0, 12.5),
        };
        let est = EstimateRow::of(&[vec![p, p], vec![p]]);
        assert_eq!(
            table(&est).expect("table").lines().next(),
            Some("step,sensor,gamma,k,x,y,z")
        );
        assert_eq!(
            parse::<EstimateRow>("e", &table(&est).expect("table")).expect("read"),
            est
        );
        let traj = vec![TrajectoryPoint {
            step: 3,
            agent: 1,
            position: Vector3::new(100.0, -100.5, 50.0),
        }];
        assert_eq!(
            table(&traj).expect("table"),
            "step,agent,x,y,z\n3,1,100,-100.5,50\n"
        );
        assert_eq!(
            parse::<TrajectoryPoint>("t", &table(&traj).expect("table")).expect("read"),
            traj
        );
        let truth = TruthRow::of(&[Sensor {
            params: p,
            noise_var: 0.1 + 0.2,
        }]);
        assert_eq!(
            parse::<TruthRow>("t", &table(&truth).expect("table")).expect("read"),
            truth
        );
        let world = [WorldRow {
            step: 0,
            seconds: 0.5,
            move_latency: None,
        }];
        assert_eq!(
            table(&world).expect("table"),
            "step,seconds,move_latency\n0,0.5,\n"
        );
        assert_eq!(
            parse::<WorldRow>("w", &table(&world).expect("table")).expect("read"),
            world
        );
        let est_log = [EstimatorRow {
            step: 1,
            cost: f64::INFINITY,
            seconds: 1e-3,
            measurement_latency: Some(2.5e-6),
            capped: 2,
        }];
        assert_eq!(
            table(&est_log).expect("table").lines().next(),
            Some("step,cost,seconds,measurement_latency,capped")
        );
        assert_eq!(
            parse::<EstimatorRow>("e", &table(&est_log).expect("table")).expect("read"),
            est_log
        );
        let plan = [PlannerRow {
            step: 2,
            agent: 0,
            seconds: 0.01,
            cost: 123.5,
            leaves: 1,
            leaves_skipped: u64::MAX,
            subtrees_pruned: 0,
            estimate_latency: None,
            gap: Some(0.5),
            cost_at_estimate: Some(123.5),
            cost_at_truth: None,
        }];
        assert_eq!(
            parse::<PlannerRow>("p", &table(&plan).expect("table")).expect("read"),
            plan
        );
        let ev = [EventRow {
            seconds: 1.2345,
            role: "worker-1".into(),
            pid: 42,
            event: "exited (signal: 9 (SIGKILL))".into(),
        }];
        assert_eq!(
            table(&ev).expect("table"),
            "seconds,role,pid,event\n1.234,worker-1,42,exited (signal: 9 (SIGKILL))\n"
        );
        // The supervisor's event with a comma in it: quoted, and read back whole.
        let killed = [EventRow {
            seconds: 3.5,
            role: "planner".into(),
            pid: 9,
            event: "killed, as it did not leave when told (SIGTERM, 2 s)".into(),
        }];
        let text = table(&killed).expect("table");
        assert_eq!(
            text,
            "seconds,role,pid,event\n\
             3.500,planner,9,\"killed, as it did not leave when told (SIGTERM, 2 s)\"\n"
        );
        assert_eq!(
            parse::<EventRow>("events.csv", &text).expect("read"),
            killed
        );
        let res = [ResourceRow {
            seconds: 2.0,
            role: "world".into(),
            pid: 7,
            rss_kib: 12000,
            cpu_seconds: 0.256,
        }];
        assert_eq!(
            table(&res).expect("table"),
            "seconds,role,pid,rss_kib,cpu_seconds\n2.000,world,7,12000,0.26\n"
        );
    }
}
