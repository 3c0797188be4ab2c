//! `fimrh estimate`: the model fitted to a recorded flight, with no planner. The flight is a CSV
//! of measurements taken anywhere (a real drone's log, or a replayed run); the fit is the
//! estimator of the closed loop, step by step, so a run's own measurements give that run's
//! estimates bit for bit.
//!
//! The file: a header line naming the columns, then one row per measurement of one sensor:
//!
//! | column | meaning |
//! |---|---|
//! | `time` | when (any finite number: seconds, or a step index); rows of one time are one step, and times increase from step to step |
//! | `agent` | which agent (0-based integer); a step may have any agents, each once per sensor |
//! | `x`, `y`, `z` | where the agent was (m), the same on every row of one agent and time |
//! | `sensor` | which sensor (0-based, below the config's `world.sensors`) |
//! | `rss` | the received signal strength (dB) |
//! | `noise_var` | optional: the sensor's noise variance (dB²), the same on all its rows |
//!
//! Columns may come in any order; others are ignored; lines that start with `#` and empty lines
//! are skipped; a UTF-8 byte order mark before the header is skipped. Every agent of a step has
//! one row for every sensor. Positions, RSS and noise variances must lie inside the limits of
//! every measurement ([`fimrh_core::config::limits`]), the same as a config's and an external
//! world's. A message quotes at most [`QUOTE_CHARS`] characters of a field.

use crate::figures::{self, CostSeries, TrajectoryPanel};
use crate::LabError;
use fimrh_core::closed_loop::{EstimatorRole, TrajectoryPoint};
use fimrh_core::config::{limits, Config};
use fimrh_core::fisher::Block;
use fimrh_core::model::NodeParams;
use fimrh_core::nalgebra::Vector3;
use fimrh_run::dir::{self, EstimateRow, Fields, Record, Row};
use std::collections::BTreeMap;
use std::path::Path;

/// The agents of the step being read: agent → (its first line, position, RSS per sensor).
type Pending = BTreeMap<usize, (usize, [f64; 3], Vec<Option<f64>>)>;

/// The columns a flight file must have.
pub const REQUIRED: [&str; 7] = ["time", "agent", "x", "y", "z", "sensor", "rss"];

/// Most characters of a field that a message quotes; a longer one is cut there and ends in `…`.
pub const QUOTE_CHARS: usize = 80;

/// `text` for a message: its first [`QUOTE_CHARS`] characters, and `…` if it is longer.
fn quote(text: &str) -> String {
    match text.char_indices().nth(QUOTE_CHARS) {
        Some((cut, _)) => format!("{}…", &text[..cut]),
        None => text.to_string(),
    }
}

/// A flight file that cannot be used; each names the line.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FlightError {
    /// The file cannot be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A line is wrong.
    #[error("{path} line {line}: {what}")]
    Line {
        /// The file.
        path: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        what: String,
    },
    /// Something the file lacks as a whole.
    #[error("{path}: {what}")]
    File {
        /// The file.
        path: String,
        /// What is wrong.
        what: String,
    },
}

/// One agent's measurement of every sensor at one step.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// The agent.
    pub agent: usize,
    /// Where it measured.
    pub position: Vector3<f64>,
    /// RSS of every sensor (dB).
    pub rss: Vec<f64>,
}

/// A recorded flight: its steps (each in agent order) and the noise variances it gave.
#[derive(Debug, Clone, PartialEq)]
pub struct Flight {
    /// The time of each step.
    pub times: Vec<f64>,
    /// Each step's samples, in agent order.
    pub steps: Vec<Vec<Sample>>,
    /// The noise variance of each sensor, if the file has the column.
    pub noise_var: Option<Vec<f64>>,
}

/// Read and check a flight file of `sensors` sensors.
pub fn read_flight(path: &Path, sensors: usize) -> Result<Flight, FlightError> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| FlightError::Read {
        path: name.clone(),
        source,
    })?;
    parse_flight(&name, &text, sensors)
}

/// One row, as read.
struct RowIn {
    line: usize,
    time: f64,
    agent: usize,
    position: [f64; 3],
    sensor: usize,
    rss: f64,
    noise_var: Option<f64>,
}

/// [`read_flight`] of the text of file `name`.
pub fn parse_flight(name: &str, text: &str, sensors: usize) -> Result<Flight, FlightError> {
    let bad = |line: usize, what: String| FlightError::Line {
        path: name.to_string(),
        line,
        what,
    };
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    let Some((head_no, head)) = lines.next() else {
        return Err(FlightError::File {
            path: name.to_string(),
            what: format!(
                "no header line (expected the columns {})",
                REQUIRED.join(",")
            ),
        });
    };
    let columns: Vec<&str> = head.split(',').map(str::trim).collect();
    let find = |c: &str| columns.iter().position(|h| *h == c);
    let mut index = [0usize; 7];
    for (slot, c) in index.iter_mut().zip(REQUIRED) {
        *slot = find(c).ok_or_else(|| {
            bad(
                head_no,
                format!(
                    "the header has no `{c}` column (it needs {}, and may have noise_var)",
                    REQUIRED.join(",")
                ),
            )
        })?;
    }
    let noise_col = find("noise_var");
    let mut rows = Vec::new();
    for (no, line) in lines {
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        if fields.len() != columns.len() {
            return Err(bad(
                no,
                format!(
                    "{} fields, but the header names {} columns",
                    fields.len(),
                    columns.len()
                ),
            ));
        }
        let num = |i: usize| -> Result<f64, FlightError> {
            let c = columns[i];
            let v: f64 = fields[i]
                .parse()
                .map_err(|_| bad(no, format!("{c} `{}` is not a number", quote(fields[i]))))?;
            if !v.is_finite() {
                return Err(bad(no, format!("{c} is {v}, not a finite number")));
            }
            Ok(v)
        };
        // A number inside its limit; the message names the column.
        let within = |i: usize, limit: limits::Limit| -> Result<f64, FlightError> {
            let v = num(i)?;
            limit
                .check(v)
                .map_err(|e| bad(no, format!("{}: {e}", columns[i])))
        };
        let int = |i: usize| -> Result<usize, FlightError> {
            let c = columns[i];
            fields[i].parse().map_err(|_| {
                bad(
                    no,
                    format!("{c} `{}` is not a non-negative integer", quote(fields[i])),
                )
            })
        };
        let sensor = int(index[5])?;
        if sensor >= sensors {
            return Err(bad(
                no,
                format!(
                    "unknown sensor {sensor}: the config has world.sensors = {sensors} \
                     (sensors 0..{})",
                    sensors.saturating_sub(1)
                ),
            ));
        }
        let noise_var = match noise_col {
            Some(i) => Some(within(i, limits::NOISE_VAR)?),
            None => None,
        };
        rows.push(RowIn {
            line: no,
            time: num(index[0])?,
            agent: int(index[1])?,
            position: [
                within(index[2], limits::POSITION)?,
                within(index[3], limits::POSITION)?,
                within(index[4], limits::POSITION)?,
            ],
            sensor,
            rss: within(index[6], limits::RSS)?,
            noise_var,
        });
    }
    if rows.is_empty() {
        return Err(FlightError::File {
            path: name.to_string(),
            what: "no measurements after the header".into(),
        });
    }
    let mut noise: Vec<Option<(f64, usize)>> = vec![None; sensors];
    let mut flight = Flight {
        times: Vec::new(),
        steps: Vec::new(),
        noise_var: None,
    };
    let mut current = Pending::new();
    let close = |current: &mut Pending, flight: &mut Flight| -> Result<(), FlightError> {
        let mut step = Vec::with_capacity(current.len());
        for (agent, (line, position, values)) in std::mem::take(current) {
            let rss: Option<Vec<f64>> = values.iter().copied().collect();
            let Some(rss) = rss else {
                let missing = values.iter().position(Option::is_none).unwrap_or(0);
                return Err(bad(
                    line,
                    format!(
                        "agent {agent} at time {} has no row for sensor {missing} (every agent \
                         of a step needs one row per sensor)",
                        flight.times.last().copied().unwrap_or(f64::NAN)
                    ),
                ));
            };
            step.push(Sample {
                agent,
                position: Vector3::from(position),
                rss,
            });
        }
        flight.steps.push(step);
        Ok(())
    };
    for r in &rows {
        match flight.times.last() {
            Some(&t) if r.time < t => {
                return Err(bad(
                    r.line,
                    format!(
                        "steps out of order: time {} comes after time {t} (rows must be sorted \
                         by time)",
                        r.time
                    ),
                ))
            }
            Some(&t) if r.time == t => {}
            _ => {
                if !flight.times.is_empty() {
                    close(&mut current, &mut flight)?;
                }
                flight.times.push(r.time);
            }
        }
        let entry = current
            .entry(r.agent)
            .or_insert_with(|| (r.line, r.position, vec![None; sensors]));
        if entry.1 != r.position {
            return Err(bad(
                r.line,
                format!(
                    "agent {} at time {} is at {:?} here but at {:?} on line {}",
                    r.agent, r.time, r.position, entry.1, entry.0
                ),
            ));
        }
        if entry.2[r.sensor].replace(r.rss).is_some() {
            return Err(bad(
                r.line,
                format!(
                    "a second row for agent {}, sensor {} at time {}",
                    r.agent, r.sensor, r.time
                ),
            ));
        }
        if let Some(v) = r.noise_var {
            match noise[r.sensor] {
                None => noise[r.sensor] = Some((v, r.line)),
                Some((w, at)) if w != v => {
                    return Err(bad(
                        r.line,
                        format!(
                            "noise_var {v} of sensor {} differs from {w} on line {at} (it is the \
                             sensor's known variance)",
                            r.sensor
                        ),
                    ))
                }
                Some(_) => {}
            }
        }
    }
    close(&mut current, &mut flight)?;
    if noise_col.is_some() {
        flight.noise_var = noise.iter().map(|n| n.map(|(v, _)| v)).collect();
    }
    Ok(flight)
}

/// `final.csv`: the final estimate of one sensor and its CRLB standard deviations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FinalRow {
    /// Sensor index.
    pub sensor: usize,
    /// θ̂.
    pub params: NodeParams,
    /// √ of the diagonal of the inverse of the accumulated information at θ̂, in the order
    /// γ, K, x, y, z (infinite where the information is singular).
    pub sd: [f64; 5],
}

impl Row for FinalRow {
    const COLUMNS: &'static [&'static str] = &[
        "sensor", "gamma", "k", "x", "y", "z", "sd_gamma", "sd_k", "sd_x", "sd_y", "sd_z",
    ];

    fn write(&self, f: &mut Fields<'_>) {
        let p = &self.params;
        f.push(self.sensor)
            .push(p.gamma)
            .push(p.k)
            .push(p.position.x)
            .push(p.position.y)
            .push(p.position.z);
        for v in self.sd {
            f.push(v);
        }
    }

    fn read(r: &Record<'_>) -> Result<Self, dir::DirError> {
        Ok(Self {
            sensor: r.get(0)?,
            params: NodeParams {
                gamma: r.get(1)?,
                k: r.get(2)?,
                position: Vector3::new(r.get(3)?, r.get(4)?, r.get(5)?),
            },
            sd: [r.get(6)?, r.get(7)?, r.get(8)?, r.get(9)?, r.get(10)?],
        })
    }
}

/// The file name of the final estimate.
pub const FINAL: &str = "final.csv";
/// The stem of the figures.
pub const FIGURE: &str = "estimate";
/// The stem of the cost figure.
pub const COST_FIGURE: &str = "cost";
/// Every file [`write`] writes (each figure as .svg and .png).
pub const FILES: [&str; 7] = [
    dir::ESTIMATES,
    FINAL,
    dir::TRAJECTORY,
    "estimate.svg",
    "estimate.png",
    "cost.svg",
    "cost.png",
];

/// What [`fit`] found.
#[derive(Debug, Clone)]
pub struct Fit {
    /// The estimate after each step.
    pub estimates: Vec<Vec<NodeParams>>,
    /// tr F⁻¹ at the estimate after each step.
    pub costs: Vec<f64>,
    /// The final rows.
    pub last: Vec<FinalRow>,
}

/// CRLB standard deviations of one block: √diag(F⁻¹), infinite if F is singular.
fn crlb_sd(block: &Block) -> [f64; 5] {
    match block.cholesky() {
        Some(c) => {
            let inv = c.inverse();
            std::array::from_fn(|i| inv[(i, i)].max(0.0).sqrt())
        }
        None => [f64::INFINITY; 5],
    }
}

/// Fit `config`'s model to `flight` with these noise variances, step by step as the closed
/// loop's estimator does.
pub fn fit(config: &Config, flight: &Flight, noise_var: Vec<f64>) -> Fit {
    let mut role = EstimatorRole::new(config, noise_var);
    let mut estimates = Vec::with_capacity(flight.steps.len());
    let mut costs = Vec::with_capacity(flight.steps.len());
    let mut information = Vec::new();
    for step in &flight.steps {
        let e = role.step(step.iter().map(|s| (s.position, s.rss.as_slice())));
        costs.push(e.cost);
        estimates.push(e.params);
        information = e.information;
    }
    let last = estimates
        .last()
        .map(|est| {
            est.iter()
                .zip(&information)
                .enumerate()
                .map(|(sensor, (&params, f))| FinalRow {
                    sensor,
                    params,
                    sd: crlb_sd(f),
                })
                .collect()
        })
        .unwrap_or_default();
    Fit {
        estimates,
        costs,
        last,
    }
}

/// Write the fit into `out`: estimates.csv, final.csv, trajectory.csv (the flight's positions),
/// and the figures (the flight with the final estimate; tr F⁻¹ per step).
pub fn write(config: &Config, flight: &Flight, fit: &Fit, out: &Path) -> Result<(), LabError> {
    dir::write_table(out, dir::ESTIMATES, &EstimateRow::of(&fit.estimates))?;
    dir::write_table(out, FINAL, &fit.last)?;
    let trajectory: Vec<TrajectoryPoint> = flight
        .steps
        .iter()
        .enumerate()
        .flat_map(|(step, samples)| {
            samples.iter().map(move |s| TrajectoryPoint {
                step,
                agent: s.agent,
                position: s.position,
            })
        })
        .collect();
    dir::write_table(out, dir::TRAJECTORY, &trajectory)?;
    let ranges = config.ranges();
    let region = [
        [ranges[2].0, ranges[2].1],
        [ranges[3].0, ranges[3].1],
        [ranges[4].0, ranges[4].1],
    ];
    let panel = TrajectoryPanel {
        method: "recorded flight".into(),
        path: trajectory
            .iter()
            .map(|p| [p.position.x, p.position.y, p.position.z])
            .collect(),
        truth: Vec::new(),
        estimate: fit
            .last
            .iter()
            .map(|r| {
                [
                    r.params.position.x,
                    r.params.position.y,
                    r.params.position.z,
                ]
            })
            .collect(),
    };
    let figure = |stem: &str, e| LabError::Figure {
        stem: stem.to_string(),
        source: e,
    };
    figures::trajectories(out, FIGURE, &[panel], region).map_err(|e| figure(FIGURE, e))?;
    let series = CostSeries {
        method: "tr F⁻¹ at the estimate".into(),
        median: fit.costs.clone(),
        q1: fit.costs.clone(),
        q3: fit.costs.clone(),
    };
    figures::cost_curves(out, COST_FIGURE, &[series]).map_err(|e| figure(COST_FIGURE, e))?;
    Ok(())
}

/// The final trace of the fit (tr F⁻¹ at the final estimate).
pub fn final_trace(fit: &Fit) -> f64 {
    fit.costs.last().copied().unwrap_or(f64::NAN)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Flight, FlightError> {
        parse_flight("f.csv", text, 2)
    }

    #[test]
    fn reads_steps_in_agent_order_with_columns_in_any_order() {
        let f = parse(
            "# a comment\nsensor,rss,time,agent,x,y,z,extra\n\
             1,-41,0,1,1,2,3,a\n0,-40,0,1,1,2,3,b\n0,-50,0,0,0,0,9,c\n1,-51,0,0,0,0,9,d\n\
             0,-60,2.5,0,1,1,9,e\n1,-61,2.5,0,1,1,9,f\n",
        )
        .expect("valid");
        assert_eq!(f.times, [0.0, 2.5]);
        assert_eq!(f.steps[0].len(), 2);
        assert_eq!(f.steps[0][0].agent, 0);
        assert_eq!(f.steps[0][0].rss, [-50.0, -51.0]);
        assert_eq!(f.steps[0][1].rss, [-40.0, -41.0]);
        assert_eq!(f.steps[1][0].position, Vector3::new(1.0, 1.0, 9.0));
        assert_eq!(f.noise_var, None);
    }

    #[test]
    fn refuses_bad_files_naming_the_line() {
        let head = "time,agent,x,y,z,sensor,rss,noise_var\n";
        let cases = [
            (
                "time,agent,x,y,sensor,rss\n0,0,0,0,0,-1\n",
                1,
                "no `z` column",
            ),
            (
                &*format!("{head}0,0,0,0,1,0,NaN,2\n"),
                2,
                "not a finite number",
            ),
            (
                &*format!("{head}0,0,0,0,1,0,inf,2\n"),
                2,
                "not a finite number",
            ),
            (&*format!("{head}0,0,0,0,1,7,-1,2\n"), 2, "unknown sensor 7"),
            (
                &*format!("{head}1,0,0,0,1,0,-1,2\n1,0,0,0,1,1,-1,2\n0,0,0,0,1,0,-1,2\n"),
                4,
                "out of order",
            ),
            (
                &*format!("{head}0,0,0,0,1,0,-1,2\n1,0,0,0,1,0,-1,2\n"),
                2,
                "no row for sensor 1",
            ),
            (
                &*format!("{head}0,0,0,0,1,0,-1,2\n0,0,0,0,1,0,-1,2\n"),
                3,
                "a second row",
            ),
            (
                &*format!("{head}0,0,0,0,1,0,-1,2\n0,0,0,0,2,1,-1,2\n"),
                3,
                "is at",
            ),
            (
                &*format!("{head}0,0,0,0,1,0,-1,2\n0,0,0,0,1,1,-1,0\n"),
                3,
                "noise_var: σ² (dB²) must be in [1e-6, 1e6], got 0.0",
            ),
            (
                &*format!("{head}0,0,0,0,1,0,-1,1e-310\n"),
                2,
                "noise_var: σ² (dB²) must be in [1e-6, 1e6], got 1e-310",
            ),
            (
                &*format!("{head}0,0,0,0,1,0,1e305,2\n"),
                2,
                "rss: an RSS (dB) must be in [-1e6, 1e6], got 1e305",
            ),
            (
                &*format!("{head}0,0,0,1e300,1,0,-1,2\n"),
                2,
                "y: a measurement position's coordinate (m) must be in",
            ),
            (&*format!("{head}0,0,0,0,1,0,-1\n"), 2, "7 fields"),
            (&*format!("{head}0,x,0,0,1,0,-1,2\n"), 2, "agent `x`"),
        ];
        for (text, line, what) in cases {
            let e = parse(text).expect_err(what);
            let msg = e.to_string();
            assert!(msg.contains(&format!("line {line}:")), "{what}: {msg}");
            assert!(msg.contains(what), "{what}: {msg}");
        }
        let e = parse("").expect_err("empty");
        assert!(e.to_string().contains("no header"), "{e}");
    }

    #[test]
    fn a_byte_order_mark_is_skipped_and_a_long_field_is_quoted_short() {
        let body = "time,agent,x,y,z,sensor,rss\n0,0,1,2,30,0,-40\n0,0,1,2,30,1,-41\n";
        let with_bom = parse(&format!("\u{feff}{body}")).expect("a BOM before the header");
        assert_eq!(with_bom, parse(body).expect("valid"));
        let long = "9".repeat(1000) + "x";
        let e = parse(&format!(
            "time,agent,x,y,z,sensor,rss\n0,0,{long},2,30,0,-40\n"
        ))
        .expect_err("not a number");
        let msg = e.to_string();
        assert!(msg.starts_with("f.csv line 2: x `"), "{msg}");
        assert!(msg.contains(&format!("`{}…`", "9".repeat(80))), "{msg}");
        assert!(
            msg.chars().count() < 160,
            "{} characters",
            msg.chars().count()
        );
        // Cut at a character, not a byte: 100 two-byte characters.
        let e = parse(&format!(
            "time,agent,x,y,z,sensor,rss\n0,{},1,2,30,0,-40\n",
            "é".repeat(100)
        ))
        .expect_err("not an integer");
        assert!(
            e.to_string().contains(&format!("`{}…`", "é".repeat(80))),
            "{e}"
        );
    }

    /// The estimator itself stays finite and inside its box on measurements beyond the limits
    /// the reader enforces (an RSS whose square overflows): it used to panic in a clamp whose
    /// bounds had become NaN.
    #[test]
    fn the_fit_survives_measurements_whose_sums_overflow() {
        let config = Config::from_toml(include_str!("../../../config/quick.toml")).expect("quick");
        let sensors = config.world.sensors;
        let steps = (0..8)
            .map(|t| {
                let rss = vec![if t == 4 { 1e306 } else { -40.0 - t as f64 }; sensors];
                vec![Sample {
                    agent: 0,
                    position: Vector3::new(7.0 * t as f64, 3.0 * t as f64, 30.0),
                    rss,
                }]
            })
            .collect();
        let flight = Flight {
            times: (0..8).map(f64::from).collect(),
            steps,
            noise_var: None,
        };
        let f = fit(&config, &flight, vec![2.0; sensors]);
        let ranges = config.ranges();
        for est in &f.estimates {
            for p in est {
                let v = [p.gamma, p.k, p.position.x, p.position.y, p.position.z];
                for (v, (lo, hi)) in v.iter().zip(ranges) {
                    assert!((lo..=hi).contains(v), "{v} outside [{lo}, {hi}]");
                }
            }
        }
    }
}
