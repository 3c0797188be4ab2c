//! The run's measurement log: `measurements.csv` in the run directory.
//!
//! The world sends a step's measurements, then appends them to the log and flushes it, before
//! it sends anything of the next step (writing after the send keeps the file write off the
//! closed loop's critical path). So when a measurement of step k arrives, the log holds every
//! step before k; a step sent before a restarted estimator subscribed is in the log or about to
//! be. A restarted estimator replays the log and ends up in the state it would have had without
//! the fault. Numbers are written with Rust's
//! shortest round-trip formatting, so a replayed value is bit-for-bit the sent one.
//!
//! The first line names the run (`# fimrh measurement log, run <id>`); a log of another run is
//! never replayed. A torn last line or an incomplete last step (the world died while writing)
//! is ignored.

use super::DirError;
use fimrh_ipc::{Measurement, MAX_SENSORS};
use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};

/// The log's file name in the run directory.
pub const LOG_FILE: &str = "measurements.csv";

fn header_line(run_id: &str) -> String {
    format!("# fimrh measurement log, run {run_id}")
}

/// The world's side: an append-only writer.
#[derive(Debug)]
pub struct MeasurementLog {
    path: PathBuf,
    file: BufWriter<File>,
    /// The current step's lines.
    line: String,
}

impl MeasurementLog {
    /// Start the log of run `run_id` in `dir` (an existing log is replaced).
    pub fn create(dir: &Path, run_id: &str, sensors: usize) -> Result<Self, DirError> {
        let path = dir.join(LOG_FILE);
        let io = |source| DirError::Io {
            path: path.clone(),
            cause: source,
        };
        std::fs::create_dir_all(dir).map_err(io)?;
        let mut file = BufWriter::new(File::create(&path).map_err(io)?);
        let mut head = header_line(run_id);
        head.push_str("\nstep,agent,x,y,z");
        for j in 0..sensors {
            let _ = write!(head, ",rss_{j}");
        }
        for j in 0..sensors {
            let _ = write!(head, ",noise_var_{j}");
        }
        head.push('\n');
        file.write_all(head.as_bytes()).map_err(io)?;
        file.flush().map_err(io)?;
        Ok(Self {
            path,
            file,
            line: String::new(),
        })
    }

    /// Append one step's measurements and flush them to the operating system.
    pub fn append_step(&mut self, step: &[Measurement]) -> Result<(), DirError> {
        self.line.clear();
        for m in step {
            let n = (m.sensors as usize).min(MAX_SENSORS);
            let _ = write!(
                self.line,
                "{},{},{},{},{}",
                m.step, m.agent, m.position[0], m.position[1], m.position[2]
            );
            for v in m.rss[..n].iter().chain(&m.noise_var[..n]) {
                let _ = write!(self.line, ",{v}");
            }
            self.line.push('\n');
        }
        self.file
            .write_all(self.line.as_bytes())
            .and_then(|()| self.file.flush())
            .map_err(|source| DirError::Io {
                path: self.path.clone(),
                cause: source,
            })
    }
}

/// The estimator's side: the complete steps of run `run_id`'s log in `dir`, each in agent
/// order. A missing log, or one of another run, is empty. A malformed line is an error (the log
/// is written by the world only), except a torn last line.
pub fn read_steps(
    dir: &Path,
    run_id: &str,
    agents: usize,
    sensors: usize,
) -> Result<Vec<Vec<Measurement>>, DirError> {
    let path = dir.join(LOG_FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(cause) => return Err(DirError::Io { path, cause }),
    };
    let mut lines = text.split_inclusive('\n');
    if lines.next().map(str::trim_end) != Some(header_line(run_id).as_str()) {
        return Ok(Vec::new());
    }
    let _column_names = lines.next();
    let bad = |no: usize, why: &str| DirError::Parse {
        file: path.display().to_string(),
        line: no + 3,
        what: why.to_string(),
    };
    let mut steps: Vec<Vec<Measurement>> = Vec::new();
    for (no, line) in lines.enumerate() {
        let Some(line) = line.strip_suffix('\n') else {
            break; // torn: the world died while writing it
        };
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != 5 + 2 * sensors {
            return Err(bad(no, "wrong number of fields"));
        }
        let int = |i: usize| fields[i].parse::<u64>().map_err(|_| bad(no, "bad integer"));
        let num = |i: usize| fields[i].parse::<f64>().map_err(|_| bad(no, "bad number"));
        let (step, agent) = (int(0)?, int(1)?);
        let mut m = Measurement {
            step,
            agent: u32::try_from(agent).map_err(|_| bad(no, "bad agent"))?,
            sensors: sensors as u32,
            position: [num(2)?, num(3)?, num(4)?],
            rss: [0.0; MAX_SENSORS],
            noise_var: [0.0; MAX_SENSORS],
            sent_ns: 0,
        };
        for j in 0..sensors {
            m.rss[j] = num(5 + j)?;
            m.noise_var[j] = num(5 + sensors + j)?;
        }
        // Steps are consecutive from 0 and agents in order within a step.
        let expected = match steps.last() {
            Some(s) if s.len() < agents => (steps.len() as u64 - 1, s.len() as u64),
            _ => (steps.len() as u64, 0),
        };
        if (step, agent) != expected {
            return Err(bad(no, "out of order"));
        }
        if agent == 0 {
            steps.push(Vec::with_capacity(agents));
        }
        if let Some(s) = steps.last_mut() {
            s.push(m);
        }
    }
    if steps.last().is_some_and(|s| s.len() < agents) {
        steps.pop();
    }
    Ok(steps)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(step: u64, agent: u32, x: f64) -> Measurement {
        let mut v = Measurement {
            step,
            agent,
            sensors: 2,
            position: [x, -1.0 / 3.0, 1e-300],
            rss: [0.0; MAX_SENSORS],
            noise_var: [0.0; MAX_SENSORS],
            sent_ns: 0,
        };
        v.rss[0] = -45.123456789012345;
        v.rss[1] = std::f64::consts::PI * 1e7;
        v.noise_var[0] = 2.0;
        v.noise_var[1] = 0.1 + 0.2;
        v
    }

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("fimrh-ipc-log-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn replays_bit_for_bit_and_drops_a_torn_tail() {
        let d = dir("roundtrip");
        let mut log = MeasurementLog::create(&d, "r1", 2).expect("create");
        log.append_step(&[m(0, 0, 1.5), m(0, 1, -2.25)])
            .expect("append");
        log.append_step(&[m(1, 0, 0.1), m(1, 1, 7.0)])
            .expect("append");
        log.append_step(&[m(2, 0, 3.0)]).expect("half a step");
        drop(log);
        // A torn line at the end.
        let path = d.join(LOG_FILE);
        let mut text = std::fs::read_to_string(&path).expect("read");
        text.push_str("2,1,4.0,5");
        std::fs::write(&path, text).expect("write");
        let steps = read_steps(&d, "r1", 2, 2).expect("read");
        assert_eq!(steps.len(), 2, "the incomplete step 2 is dropped");
        let want = [[m(0, 0, 1.5), m(0, 1, -2.25)], [m(1, 0, 0.1), m(1, 1, 7.0)]];
        for (got, want) in steps.iter().zip(&want) {
            for (g, w) in got.iter().zip(want) {
                assert_eq!((g.step, g.agent, g.sensors), (w.step, w.agent, w.sensors));
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&g.position), bits(&w.position));
                assert_eq!(bits(&g.rss), bits(&w.rss));
                assert_eq!(bits(&g.noise_var), bits(&w.noise_var));
            }
        }
        assert!(read_steps(&d, "another-run", 2, 2)
            .expect("read")
            .is_empty());
        assert!(read_steps(&dir("missing"), "r1", 2, 2)
            .expect("read")
            .is_empty());
    }

    #[test]
    fn rejects_a_log_out_of_order() {
        let d = dir("order");
        let mut log = MeasurementLog::create(&d, "r", 2).expect("create");
        log.append_step(&[m(0, 0, 1.0), m(0, 1, 1.0)])
            .expect("append");
        log.append_step(&[m(2, 0, 1.0), m(2, 1, 1.0)])
            .expect("append");
        let e = read_steps(&d, "r", 2, 2).expect_err("step 1 is missing");
        assert!(e.to_string().contains("out of order"), "{e}");
    }
}
