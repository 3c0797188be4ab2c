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
use fimrh_core::fisher::{self, Block};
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
    #[error("cannot read {path}: {cause}")]
    Read {
        /// The file.
        path: String,
        /// The cause.
        cause: std::io::Error,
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

/// A recorded flight, whole: its steps (each in agent order) and the noise variances it gave
/// (what the reader's tests compare).
#[cfg(test)]
#[derive(Debug, Clone, PartialEq)]
pub struct Flight {
    /// The time of each step.
    pub times: Vec<f64>,
    /// Each step's samples, in agent order.
    pub steps: Vec<Vec<Sample>>,
    /// The noise variance of each sensor, if the file has the column.
    pub noise_var: Option<Vec<f64>>,
}

/// One step of a flight: its time and its samples, in agent order.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// When.
    pub time: f64,
    /// Each agent's sample.
    pub samples: Vec<Sample>,
}

/// One row, as read.
#[derive(Debug)]
struct RowIn {
    line: usize,
    time: f64,
    agent: usize,
    position: [f64; 3],
    sensor: usize,
    rss: f64,
    noise_var: Option<f64>,
}

/// A flight file read one step at a time, in one pass: what it holds at once is one line and
/// one step, whatever the file's length. Every row is checked as it is read; an error names the
/// line.
#[derive(Debug)]
pub struct FlightReader<R> {
    name: String,
    input: R,
    /// The line being read and its number.
    text: String,
    line: usize,
    sensors: usize,
    columns: Vec<String>,
    /// Where each of [`REQUIRED`] is among the columns.
    index: [usize; 7],
    noise_col: Option<usize>,
    /// Each sensor's noise variance and the line that first gave it.
    noise: Vec<Option<(f64, usize)>>,
    /// The step being put together: its time and agents.
    time: Option<f64>,
    current: Pending,
    /// The first row of the next step, read while ending this one.
    held: Option<RowIn>,
    /// A step read ahead ([`FlightReader::noise_var`]).
    ready: Option<Step>,
    steps: usize,
}

impl FlightReader<std::io::BufReader<std::fs::File>> {
    /// Open the flight file at `path` of `sensors` sensors and read its header.
    pub fn open(path: &Path, sensors: usize) -> Result<Self, FlightError> {
        let name = path.display().to_string();
        let file = std::fs::File::open(path).map_err(|source| FlightError::Read {
            path: name.clone(),
            cause: source,
        })?;
        Self::new(&name, std::io::BufReader::new(file), sensors)
    }
}

impl<R: std::io::BufRead> FlightReader<R> {
    /// A reader of the flight in `input` (file `name`, for messages) of `sensors` sensors; the
    /// header is read here.
    pub fn new(name: &str, input: R, sensors: usize) -> Result<Self, FlightError> {
        let mut r = Self {
            name: name.to_string(),
            input,
            text: String::new(),
            line: 0,
            sensors,
            columns: Vec::new(),
            index: [0; 7],
            noise_col: None,
            noise: vec![None; sensors],
            time: None,
            current: Pending::new(),
            held: None,
            ready: None,
            steps: 0,
        };
        if !r.next_line()? {
            return Err(FlightError::File {
                path: r.name,
                what: format!(
                    "no header line (expected the columns {})",
                    REQUIRED.join(",")
                ),
            });
        }
        r.columns = r.text.split(',').map(|c| c.trim().to_string()).collect();
        for (slot, c) in r.index.iter_mut().zip(REQUIRED) {
            *slot = r
                .columns
                .iter()
                .position(|h| h == c)
                .ok_or_else(|| FlightError::Line {
                    path: r.name.clone(),
                    line: r.line,
                    what: format!(
                        "the header has no `{c}` column (it needs {}, and may have noise_var)",
                        REQUIRED.join(",")
                    ),
                })?;
        }
        r.noise_col = r.columns.iter().position(|h| h == "noise_var");
        Ok(r)
    }

    /// Whether the file has a noise_var column.
    pub fn has_noise_column(&self) -> bool {
        self.noise_col.is_some()
    }

    /// The noise variance of every sensor from the noise_var column (`None` without one). It is
    /// known after the first step, which holds a row of every sensor: the step is read ahead
    /// here if need be, and [`FlightReader::next_step`] still gives it.
    pub fn noise_var(&mut self) -> Result<Option<Vec<f64>>, FlightError> {
        if self.noise_col.is_none() {
            return Ok(None);
        }
        if self.steps == 0 && self.ready.is_none() {
            self.ready = self.read_step()?;
        }
        Ok(self.noise.iter().map(|n| n.map(|(v, _)| v)).collect())
    }

    /// The next step; `None` after the last. A file without measurements is an error.
    pub fn next_step(&mut self) -> Result<Option<Step>, FlightError> {
        match self.ready.take() {
            Some(s) => Ok(Some(s)),
            None => self.read_step(),
        }
    }

    fn bad(&self, line: usize, what: String) -> FlightError {
        FlightError::Line {
            path: self.name.clone(),
            line,
            what,
        }
    }

    /// Read the next line that is neither empty nor a comment into `text` (trimmed; a byte
    /// order mark before the first line skipped); false at the end of the file.
    fn next_line(&mut self) -> Result<bool, FlightError> {
        loop {
            self.text.clear();
            let n = self
                .input
                .read_line(&mut self.text)
                .map_err(|source| FlightError::Read {
                    path: self.name.clone(),
                    cause: source,
                })?;
            if n == 0 {
                return Ok(false);
            }
            self.line += 1;
            let mut t = self.text.trim();
            if self.line == 1 {
                t = t.strip_prefix('\u{feff}').unwrap_or(t).trim_start();
            }
            if !t.is_empty() && !t.starts_with('#') {
                let t = t.to_string();
                self.text = t;
                return Ok(true);
            }
        }
    }

    /// The next row; `None` at the end of the file.
    fn read_row(&mut self) -> Result<Option<RowIn>, FlightError> {
        if !self.next_line()? {
            return Ok(None);
        }
        let no = self.line;
        let fields: Vec<&str> = self.text.split(',').map(str::trim).collect();
        let columns = &self.columns;
        if fields.len() != columns.len() {
            return Err(self.bad(
                no,
                format!(
                    "{} fields, but the header names {} columns",
                    fields.len(),
                    columns.len()
                ),
            ));
        }
        let num = |i: usize| -> Result<f64, FlightError> {
            let c = &columns[i];
            let v: f64 = fields[i]
                .parse()
                .map_err(|_| self.bad(no, format!("{c} `{}` is not a number", quote(fields[i]))))?;
            if !v.is_finite() {
                return Err(self.bad(no, format!("{c} is {v}, not a finite number")));
            }
            Ok(v)
        };
        // A number inside its limit; the message names the column.
        let within = |i: usize, limit: limits::Limit| -> Result<f64, FlightError> {
            let v = num(i)?;
            limit
                .check(v)
                .map_err(|e| self.bad(no, format!("{}: {e}", columns[i])))
        };
        let int = |i: usize| -> Result<usize, FlightError> {
            fields[i].parse().map_err(|_| {
                self.bad(
                    no,
                    format!(
                        "{} `{}` is not a non-negative integer",
                        columns[i],
                        quote(fields[i])
                    ),
                )
            })
        };
        let index = self.index;
        let sensor = int(index[5])?;
        if sensor >= self.sensors {
            return Err(self.bad(
                no,
                format!(
                    "unknown sensor {sensor}: the config has world.sensors = {} (sensors 0..{})",
                    self.sensors,
                    self.sensors.saturating_sub(1)
                ),
            ));
        }
        let noise_var = match self.noise_col {
            Some(i) => Some(within(i, limits::NOISE_VAR)?),
            None => None,
        };
        Ok(Some(RowIn {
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
        }))
    }

    /// Read rows up to the end of the next step.
    fn read_step(&mut self) -> Result<Option<Step>, FlightError> {
        loop {
            let row = match self.held.take() {
                Some(r) => Some(r),
                None => self.read_row()?,
            };
            let Some(row) = row else {
                return match self.time.take() {
                    Some(t) => self.close(t).map(Some),
                    None if self.steps == 0 => Err(FlightError::File {
                        path: self.name.clone(),
                        what: "no measurements after the header".into(),
                    }),
                    None => Ok(None),
                };
            };
            match self.time {
                Some(t) if row.time < t => {
                    return Err(self.bad(
                        row.line,
                        format!(
                            "steps out of order: time {} comes after time {t} (rows must be \
                             sorted by time)",
                            row.time
                        ),
                    ))
                }
                Some(t) if row.time > t => {
                    self.held = Some(row);
                    self.time = None;
                    return self.close(t).map(Some);
                }
                Some(_) => {}
                None => self.time = Some(row.time),
            }
            self.add(row)?;
        }
    }

    /// Put `r` into the step being read.
    fn add(&mut self, r: RowIn) -> Result<(), FlightError> {
        let entry = self
            .current
            .entry(r.agent)
            .or_insert_with(|| (r.line, r.position, vec![None; self.sensors]));
        if entry.1 != r.position {
            let (at, first) = (entry.0, entry.1);
            return Err(self.bad(
                r.line,
                format!(
                    "agent {} at time {} is at {:?} here but at {first:?} on line {at}",
                    r.agent, r.time, r.position
                ),
            ));
        }
        if entry.2[r.sensor].replace(r.rss).is_some() {
            return Err(self.bad(
                r.line,
                format!(
                    "a second row for agent {}, sensor {} at time {}",
                    r.agent, r.sensor, r.time
                ),
            ));
        }
        if let Some(v) = r.noise_var {
            match self.noise[r.sensor] {
                None => self.noise[r.sensor] = Some((v, r.line)),
                Some((w, at)) if w != v => {
                    return Err(self.bad(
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
        Ok(())
    }

    /// End the step of time `time`: every agent must have a row for every sensor.
    fn close(&mut self, time: f64) -> Result<Step, FlightError> {
        let mut samples = Vec::with_capacity(self.current.len());
        for (agent, (line, position, values)) in std::mem::take(&mut self.current) {
            let rss: Option<Vec<f64>> = values.iter().copied().collect();
            let Some(rss) = rss else {
                let missing = values.iter().position(Option::is_none).unwrap_or(0);
                return Err(self.bad(
                    line,
                    format!(
                        "agent {agent} at time {time} has no row for sensor {missing} (every \
                         agent of a step needs one row per sensor)"
                    ),
                ));
            };
            samples.push(Sample {
                agent,
                position: Vector3::from(position),
                rss,
            });
        }
        self.steps += 1;
        Ok(Step { time, samples })
    }
}

/// The whole flight in the text of file `name`, of `sensors` sensors.
#[cfg(test)]
pub fn parse_flight(name: &str, text: &str, sensors: usize) -> Result<Flight, FlightError> {
    collect(FlightReader::new(name, text.as_bytes(), sensors)?)
}

/// What [`check`] found in a flight file.
#[derive(Debug, Clone, PartialEq)]
pub struct Checked {
    /// Steps in the file.
    pub steps: usize,
    /// The noise variance of every sensor, if the file has the column.
    pub noise_var: Option<Vec<f64>>,
}

/// Read every line of the flight file at `path` of `sensors` sensors and check it, holding one
/// step at a time: a file that [`estimate`] would stop on is refused here, before anything is
/// written.
pub fn check(path: &Path, sensors: usize) -> Result<Checked, FlightError> {
    let mut reader = FlightReader::open(path, sensors)?;
    let mut steps = 0;
    while reader.next_step()?.is_some() {
        steps += 1;
    }
    Ok(Checked {
        steps,
        noise_var: reader.noise_var()?,
    })
}

/// Every step of `reader`.
#[cfg(test)]
fn collect<R: std::io::BufRead>(mut reader: FlightReader<R>) -> Result<Flight, FlightError> {
    let mut flight = Flight {
        times: Vec::new(),
        steps: Vec::new(),
        noise_var: None,
    };
    while let Some(step) = reader.next_step()? {
        flight.times.push(step.time);
        flight.steps.push(step.samples);
    }
    flight.noise_var = reader.noise_var()?;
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

/// The closed loop's estimator fed a flight's steps one at a time: the estimate after each, and
/// tr F⁻¹ at it.
struct Replay {
    role: EstimatorRole,
    costs: Vec<f64>,
    last: Option<(Vec<NodeParams>, Vec<Block>)>,
}

impl Replay {
    fn new(config: &Config, noise_var: Vec<f64>) -> Self {
        Self {
            role: EstimatorRole::new(config, noise_var),
            costs: Vec::new(),
            last: None,
        }
    }

    /// Take in one step's samples and re-estimate; the estimate after it.
    fn step(&mut self, samples: &[Sample]) -> &[NodeParams] {
        let e = self
            .role
            .step(samples.iter().map(|s| (s.position, s.rss.as_slice())));
        self.costs.push(e.cost);
        &self.last.insert((e.params, e.information)).0
    }

    /// The costs after every step and the final rows.
    fn finish(self) -> (Vec<f64>, Vec<FinalRow>) {
        let last = self
            .last
            .map(|(est, information)| {
                est.iter()
                    .zip(&information)
                    .enumerate()
                    .map(|(sensor, (&params, f))| FinalRow {
                        sensor,
                        params,
                        sd: fisher::crlb_sd(f),
                    })
                    .collect()
            })
            .unwrap_or_default();
        (self.costs, last)
    }
}

/// A fit that could not end: a line of the flight, or a file it writes.
#[derive(Debug, thiserror::Error)]
pub enum EstimateError {
    /// The flight file (the user's input).
    #[error(transparent)]
    Flight(#[from] FlightError),
    /// Writing the output.
    #[error(transparent)]
    Write(#[from] LabError),
}

impl From<dir::DirError> for EstimateError {
    fn from(e: dir::DirError) -> Self {
        Self::Write(e.into())
    }
}

/// What [`estimate`] fitted.
#[derive(Debug, Clone)]
pub struct Estimated {
    /// Steps read.
    pub steps: usize,
    /// Samples read (one agent's measurement of every sensor).
    pub samples: usize,
    /// tr F⁻¹ at the final estimate.
    pub final_trace: f64,
    /// The final rows.
    pub last: Vec<FinalRow>,
}

/// A progress bar over the `len` steps of a flight, drawn (on a terminal) once the fit has run a
/// second.
struct Progress {
    bar: indicatif::ProgressBar,
    start: std::time::Instant,
    shown: bool,
}

impl Progress {
    fn new(len: u64) -> Self {
        let bar = indicatif::ProgressBar::with_draw_target(
            Some(len),
            indicatif::ProgressDrawTarget::hidden(),
        );
        if let Ok(style) = indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] step {pos}/{len} of the flight, eta {eta}",
        ) {
            bar.set_style(style.progress_chars("=> "));
        }
        Self {
            bar,
            start: std::time::Instant::now(),
            shown: false,
        }
    }

    fn update(&mut self, steps: usize) {
        if !self.shown && self.start.elapsed() >= std::time::Duration::from_secs(1) {
            self.bar
                .set_draw_target(indicatif::ProgressDrawTarget::stderr());
            self.shown = true;
        }
        self.bar.set_position(steps as u64);
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.bar.finish_and_clear();
    }
}

/// Fit `config`'s model to the flight that `reader` reads (`len` steps: [`check`]), with these
/// noise variances, step by step as the closed loop's estimator does, in one pass: each step's
/// estimates and positions go to estimates.csv and trajectory.csv as they come, then final.csv
/// and the figures (the flight with the final estimate; tr F⁻¹ per step) are written into
/// `out`. What it holds is the estimator's measurements, one step of the file, and a position
/// and a cost per step for the figures. A bad line ends it with no table written.
pub fn estimate<R: std::io::BufRead>(
    config: &Config,
    reader: &mut FlightReader<R>,
    len: usize,
    noise_var: Vec<f64>,
    out: &Path,
) -> Result<Estimated, EstimateError> {
    let mut replay = Replay::new(config, noise_var);
    let mut estimates = dir::StreamedTable::<EstimateRow>::create(out, dir::ESTIMATES)?;
    let mut trajectory = dir::StreamedTable::<TrajectoryPoint>::create(out, dir::TRAJECTORY)?;
    let mut path = Vec::new();
    let mut samples = 0;
    let mut progress = Progress::new(len as u64);
    let mut step = 0;
    while let Some(s) = reader.next_step()? {
        for (sensor, &params) in replay.step(&s.samples).iter().enumerate() {
            estimates.push(&EstimateRow {
                step,
                sensor,
                params,
            })?;
        }
        for x in &s.samples {
            trajectory.push(&TrajectoryPoint {
                step,
                agent: x.agent,
                position: x.position,
            })?;
            path.push([x.position.x, x.position.y, x.position.z]);
        }
        samples += s.samples.len();
        step += 1;
        progress.update(step);
    }
    drop(progress);
    let (costs, last) = replay.finish();
    estimates.finish()?;
    trajectory.finish()?;
    dir::write_table(out, FINAL, &last)?;
    figures_of(config, path, &last, &costs, out)?;
    Ok(Estimated {
        steps: step,
        samples,
        final_trace: costs.last().copied().unwrap_or(f64::NAN),
        last,
    })
}

/// The figures of a fit: the flight (`path`: every sample's position) with the final estimate,
/// and tr F⁻¹ at the estimate after each step.
fn figures_of(
    config: &Config,
    path: Vec<[f64; 3]>,
    last: &[FinalRow],
    costs: &[f64],
    out: &Path,
) -> Result<(), LabError> {
    let ranges = config.ranges();
    let region = [
        [ranges[2].0, ranges[2].1],
        [ranges[3].0, ranges[3].1],
        [ranges[4].0, ranges[4].1],
    ];
    let panel = TrajectoryPanel {
        method: "recorded flight".into(),
        path,
        truth: Vec::new(),
        estimate: last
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
        cause: e,
    };
    figures::trajectories(out, FIGURE, &[panel], region).map_err(|e| figure(FIGURE, e))?;
    let series = CostSeries {
        method: "tr F⁻¹ at the estimate".into(),
        median: costs.to_vec(),
        q1: costs.to_vec(),
        q3: costs.to_vec(),
    };
    figures::cost_curves(out, COST_FIGURE, &[series]).map_err(|e| figure(COST_FIGURE, e))?;
    Ok(())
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
        let mut replay = Replay::new(&config, vec![2.0; sensors]);
        let ranges = config.ranges();
        for t in 0..8 {
            let rss = vec![if t == 4 { 1e306 } else { -40.0 - t as f64 }; sensors];
            let sample = Sample {
                agent: 0,
                position: Vector3::new(7.0 * t as f64, 3.0 * t as f64, 30.0),
                rss,
            };
            for p in replay.step(&[sample]) {
                let v = [p.gamma, p.k, p.position.x, p.position.y, p.position.z];
                for (v, (lo, hi)) in v.iter().zip(ranges) {
                    assert!((lo..=hi).contains(v), "{v} outside [{lo}, {hi}]");
                }
            }
        }
    }
}
