//! The frames the pool sends between hosts, and their checks.
//!
//! Every frame is `"FMRH"`, the protocol version (u16), a kind (u8), and a body of little-endian
//! numbers. Only the used part of a message crosses the network (a problem of 4 sensors carries 4
//! sensors, not 64). Decoding checks everything before anything is used: the length, every count
//! and index against its limit, every number finite where it must be. A frame that fails is an
//! `Err` with the reason, for the receiver to count and drop; decoding never panics.

use fimrh_ipc::{
    Job, JobResult, Problem, WirePlan, MAX_AGENTS, MAX_DEPTH, MAX_HORIZON, MAX_SENSORS,
};

/// The version of these network frames and of the join handshake (not the shared-memory
/// protocol's, `fimrh_ipc::PROTOCOL_VERSION`). A worker whose version differs is
/// refused at join. Version 2 seals every frame after the join ([`crate::seal`]) and takes
/// challenges that the gateway does not store.
pub const NET_VERSION: u16 = 2;

const MAGIC: &[u8; 4] = b"FMRH";
/// Largest frame read (a problem of 64 sensors and 8 agents is about 17 KB; a config a few KB).
pub const MAX_FRAME: usize = 1 << 20;
/// Moves per step.
const N_MOVES: u8 = fimrh_core::plan::N_MOVES as u8;

/// What a frame is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Kind {
    /// worker → gateway: join, first step (versions).
    Hello = 1,
    /// gateway → worker: the challenge to answer with the secret.
    Challenge = 2,
    /// worker → gateway: join, second step (the proof of the secret).
    Proof = 3,
    /// gateway → worker: joined; the slot and the run's config.
    Welcome = 4,
    /// gateway → worker: refused, and why.
    Refused = 5,
    /// gateway → worker: the problem to search.
    Problem = 6,
    /// gateway → worker: a job.
    Job = 7,
    /// worker → gateway: a job's answer.
    Result = 8,
    /// gateway → worker: the run is over.
    End = 9,
    /// worker → gateway: still here (sealed, so that only the worker that joined keeps its slot
    /// served).
    Heartbeat = 10,
}

impl Kind {
    fn of(b: u8) -> Option<Kind> {
        use Kind::*;
        [
            Hello, Challenge, Proof, Welcome, Refused, Problem, Job, Result, End, Heartbeat,
        ]
        .into_iter()
        .find(|k| *k as u8 == b)
    }
}

/// A frame's header: its version and kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    /// The sender's protocol version.
    pub version: u16,
    /// What follows.
    pub kind: Kind,
}

/// Builds a frame.
#[derive(Debug)]
pub struct Writer(Vec<u8>);

impl Writer {
    /// A frame of `kind` at this build's protocol version.
    pub fn new(kind: Kind) -> Self {
        Self::with_version(kind, NET_VERSION)
    }

    /// A frame of `kind` that claims protocol `version` (a test's worker of another version).
    pub fn with_version(kind: Kind, version: u16) -> Self {
        let mut v = Vec::with_capacity(64);
        v.extend_from_slice(MAGIC);
        v.extend_from_slice(&version.to_le_bytes());
        v.push(kind as u8);
        Self(v)
    }
    /// Append a u8.
    pub fn u8(&mut self, x: u8) -> &mut Self {
        self.0.push(x);
        self
    }
    /// Append a u32.
    pub fn u32(&mut self, x: u32) -> &mut Self {
        self.0.extend_from_slice(&x.to_le_bytes());
        self
    }
    /// Append a u64.
    pub fn u64(&mut self, x: u64) -> &mut Self {
        self.0.extend_from_slice(&x.to_le_bytes());
        self
    }
    /// Append an f64, bit for bit.
    pub fn f64(&mut self, x: f64) -> &mut Self {
        self.u64(x.to_bits())
    }
    /// Append f64s.
    pub fn f64s(&mut self, xs: &[f64]) -> &mut Self {
        for &x in xs {
            self.f64(x);
        }
        self
    }
    /// Append bytes with their length (u32).
    pub fn bytes(&mut self, b: &[u8]) -> &mut Self {
        self.u32(b.len() as u32);
        self.0.extend_from_slice(b);
        self
    }
    /// The frame.
    pub fn finish(&mut self) -> Vec<u8> {
        std::mem::take(&mut self.0)
    }
}

/// Reads a frame's body, checking as it goes.
#[derive(Debug)]
pub struct Reader<'a> {
    b: &'a [u8],
}

/// Why a frame was dropped.
pub type Bad = String;

impl<'a> Reader<'a> {
    /// The header of `frame` and a reader of its body.
    pub fn open(frame: &'a [u8]) -> Result<(Header, Self), Bad> {
        if frame.len() > MAX_FRAME {
            return Err(format!(
                "a frame of {} bytes (at most {MAX_FRAME})",
                frame.len()
            ));
        }
        if frame.len() < 7 || &frame[..4] != MAGIC {
            return Err("not a fimrh frame".into());
        }
        let version = u16::from_le_bytes([frame[4], frame[5]]);
        let kind = Kind::of(frame[6]).ok_or_else(|| format!("unknown frame kind {}", frame[6]))?;
        Ok((Header { version, kind }, Self { b: &frame[7..] }))
    }

    /// A reader of `body`, a frame's body opened by [`crate::seal::Session::open`].
    pub fn body(body: &'a [u8]) -> Self {
        Self { b: body }
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], Bad> {
        if self.b.len() < n {
            return Err("a frame cut short".into());
        }
        let (h, t) = self.b.split_at(n);
        self.b = t;
        Ok(h)
    }
    /// A u8.
    pub fn u8(&mut self) -> Result<u8, Bad> {
        Ok(self.take(1)?[0])
    }
    /// A u32.
    pub fn u32(&mut self) -> Result<u32, Bad> {
        let mut a = [0; 4];
        a.copy_from_slice(self.take(4)?);
        Ok(u32::from_le_bytes(a))
    }
    /// A u64.
    pub fn u64(&mut self) -> Result<u64, Bad> {
        let mut a = [0; 8];
        a.copy_from_slice(self.take(8)?);
        Ok(u64::from_le_bytes(a))
    }
    /// A finite f64.
    pub fn finite(&mut self, what: &str) -> Result<f64, Bad> {
        let x = f64::from_bits(self.u64()?);
        if x.is_finite() {
            Ok(x)
        } else {
            Err(format!("{what} is not finite ({x})"))
        }
    }
    /// Any f64 but NaN.
    pub fn number(&mut self, what: &str) -> Result<f64, Bad> {
        let x = f64::from_bits(self.u64()?);
        if x.is_nan() {
            Err(format!("{what} is NaN"))
        } else {
            Ok(x)
        }
    }
    /// Bytes with their length, at most `most`.
    pub fn bytes(&mut self, most: usize) -> Result<&'a [u8], Bad> {
        let n = self.u32()? as usize;
        if n > most {
            return Err(format!("a field of {n} bytes (at most {most})"));
        }
        self.take(n)
    }
    /// UTF-8 text with its length, at most `most` bytes.
    pub fn text(&mut self, most: usize) -> Result<String, Bad> {
        let b = self.bytes(most)?;
        String::from_utf8(b.to_vec()).map_err(|_| "text that is not UTF-8".to_string())
    }
    /// Err unless the whole body was read.
    pub fn end(&self) -> Result<(), Bad> {
        if self.b.is_empty() {
            Ok(())
        } else {
            Err(format!("{} bytes after the end of a frame", self.b.len()))
        }
    }
}

fn count(r: &mut Reader<'_>, what: &str, most: usize) -> Result<usize, Bad> {
    let n = r.u32()? as usize;
    if n > most {
        return Err(format!("{what} = {n} (at most {most})"));
    }
    Ok(n)
}

fn put_plan(w: &mut Writer, p: &WirePlan) {
    let len = (p.len as usize).min(MAX_DEPTH);
    w.f64(p.cost).u8(len as u8);
    for &m in &p.moves[..len] {
        w.u8(m);
    }
}

fn get_moves(r: &mut Reader<'_>, what: &str) -> Result<([u8; MAX_DEPTH], usize), Bad> {
    let len = r.u8()? as usize;
    if len > MAX_DEPTH {
        return Err(format!("{what} of {len} moves (at most {MAX_DEPTH})"));
    }
    let mut moves = [0u8; MAX_DEPTH];
    for m in moves.iter_mut().take(len) {
        *m = r.u8()?;
        if *m >= N_MOVES {
            return Err(format!("{what} holds move {} (moves are 0..{N_MOVES})", *m));
        }
    }
    Ok((moves, len))
}

fn get_plan(r: &mut Reader<'_>, what: &str) -> Result<WirePlan, Bad> {
    let cost = r.number(what)?;
    let (moves, len) = get_moves(r, what)?;
    if len > 0 && !cost.is_finite() {
        return Err(format!("{what} has cost {cost}"));
    }
    Ok(if len == 0 {
        WirePlan::NONE
    } else {
        WirePlan {
            cost,
            moves,
            len: len as u32,
        }
    })
}

/// A problem as a frame: only its used part.
pub fn encode_problem(p: &Problem) -> Vec<u8> {
    let n = (p.sensors as usize).min(MAX_SENSORS);
    let agents = (p.agents as usize).min(MAX_AGENTS);
    let mut w = Writer::new(Kind::Problem);
    w.u64(p.seq)
        .u64(p.step)
        .u32(p.agent)
        .u32(n as u32)
        .u32(agents as u32);
    for x in &p.positions[..agents] {
        w.f64s(x);
    }
    for (row, &len) in p.keep_away.iter().zip(&p.keep_away_len) {
        let len = (len as usize).min(MAX_AGENTS);
        w.u32(len as u32);
        for x in &row[..len] {
            w.f64s(x);
        }
    }
    for j in 0..n {
        w.f64s(&p.params[j])
            .f64(p.noise_var[j])
            .f64s(&p.information[j]);
    }
    w.finish()
}

/// A problem from the body of a [`Kind::Problem`] frame.
pub fn decode_problem(r: &mut Reader<'_>) -> Result<Problem, Bad> {
    let mut p = Problem {
        seq: r.u64()?,
        step: r.u64()?,
        agent: r.u32()?,
        sensors: 0,
        agents: 0,
        keep_away_len: [0; MAX_HORIZON],
        positions: [[0.0; 3]; MAX_AGENTS],
        keep_away: [[[0.0; 3]; MAX_AGENTS]; MAX_HORIZON],
        params: [[0.0; 5]; MAX_SENSORS],
        noise_var: [0.0; MAX_SENSORS],
        information: [[0.0; 25]; MAX_SENSORS],
    };
    let n = count(r, "sensors", MAX_SENSORS)?;
    let agents = count(r, "agents", MAX_AGENTS)?;
    if n == 0 || agents == 0 {
        return Err("a problem with no sensor or no agent".into());
    }
    if p.agent as usize + agents > MAX_AGENTS {
        return Err(format!(
            "agents {}.. of {agents} (at most {MAX_AGENTS})",
            p.agent
        ));
    }
    p.sensors = n as u32;
    p.agents = agents as u32;
    for x in p.positions.iter_mut().take(agents) {
        for v in x.iter_mut() {
            *v = r.finite("a position")?;
        }
    }
    for i in 0..MAX_HORIZON {
        let len = count(r, "keep-away positions", MAX_AGENTS)?;
        p.keep_away_len[i] = len as u32;
        for x in p.keep_away[i].iter_mut().take(len) {
            for v in x.iter_mut() {
                *v = r.finite("a keep-away position")?;
            }
        }
    }
    for j in 0..n {
        for v in p.params[j].iter_mut() {
            *v = r.finite("an estimate")?;
        }
        let s = r.finite("a noise variance")?;
        if s <= 0.0 {
            return Err(format!("noise variance {s}"));
        }
        p.noise_var[j] = s;
        for v in p.information[j].iter_mut() {
            *v = r.finite("an information entry")?;
        }
    }
    r.end()?;
    Ok(p)
}

/// A job as a frame.
pub fn encode_job(j: &Job) -> Vec<u8> {
    let len = (j.prefix_len as usize).min(MAX_DEPTH);
    let mut w = Writer::new(Kind::Job);
    w.u64(j.seq).u32(j.id).u8(len as u8);
    for &m in &j.prefix[..len] {
        w.u8(m);
    }
    put_plan(&mut w, &j.incumbent);
    w.u64(j.budget_ns);
    w.finish()
}

/// A job from the body of a [`Kind::Job`] frame.
pub fn decode_job(r: &mut Reader<'_>) -> Result<Job, Bad> {
    let seq = r.u64()?;
    let id = r.u32()?;
    let (prefix, len) = get_moves(r, "a prefix")?;
    let incumbent = get_plan(r, "an incumbent")?;
    let budget_ns = r.u64()?;
    r.end()?;
    Ok(Job {
        seq,
        id,
        prefix_len: len as u32,
        prefix,
        incumbent,
        budget_ns,
    })
}

/// A job's answer as a frame (the worker index is the gateway's to fill in), with the
/// nanoseconds the worker held the job, from its arrival to the answer's send (a duration on
/// the worker's clock, never compared with a time of another host's).
pub fn encode_result(x: &JobResult, held_ns: u64) -> Vec<u8> {
    let mut w = Writer::new(Kind::Result);
    w.u64(x.seq).u32(x.id);
    put_plan(&mut w, &x.best);
    w.u64(x.leaves)
        .u64(x.leaves_skipped)
        .u64(x.subtrees_pruned)
        .u8(u8::from(x.finished != 0))
        .f64(x.lower_bound)
        .u64(held_ns);
    w.finish()
}

/// A job's answer from the body of a [`Kind::Result`] frame, as worker `worker`'s, and the
/// nanoseconds the worker held the job.
pub fn decode_result(r: &mut Reader<'_>, worker: u32) -> Result<(JobResult, u64), Bad> {
    let seq = r.u64()?;
    let id = r.u32()?;
    let best = get_plan(r, "a best plan")?;
    let leaves = r.u64()?;
    let leaves_skipped = r.u64()?;
    let subtrees_pruned = r.u64()?;
    let finished = r.u8()?;
    if finished > 1 {
        return Err(format!("finished = {finished}"));
    }
    let lower_bound = r.number("a lower bound")?;
    if lower_bound == f64::INFINITY {
        return Err("a lower bound of +inf".into());
    }
    let held_ns = r.u64()?;
    r.end()?;
    Ok((
        JobResult {
            seq,
            id,
            worker,
            best,
            leaves,
            leaves_skipped,
            subtrees_pruned,
            finished: u32::from(finished),
            lower_bound,
        },
        held_ns,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problem() -> Problem {
        let mut p = Problem {
            seq: 7,
            step: 3,
            agent: 0,
            sensors: 2,
            agents: 1,
            keep_away_len: [0; MAX_HORIZON],
            positions: [[0.0; 3]; MAX_AGENTS],
            keep_away: [[[0.0; 3]; MAX_AGENTS]; MAX_HORIZON],
            params: [[0.0; 5]; MAX_SENSORS],
            noise_var: [0.0; MAX_SENSORS],
            information: [[0.0; 25]; MAX_SENSORS],
        };
        p.positions[0] = [1.0, 2.5, 30.0];
        p.keep_away_len[1] = 1;
        p.keep_away[1][0] = [4.0, 5.0, 6.0];
        for j in 0..2 {
            p.params[j] = [2.0, -40.0, 10.0 * j as f64, 3.0, 0.1];
            p.noise_var[j] = 4.0;
            p.information[j] = std::array::from_fn(|i| if i % 6 == 0 { 1.5 } else { 0.0 });
        }
        p
    }

    #[test]
    fn frames_round_trip() {
        let p = problem();
        let f = encode_problem(&p);
        let (h, mut r) = Reader::open(&f).expect("header");
        assert_eq!(h.kind, Kind::Problem);
        let q = decode_problem(&mut r).expect("problem");
        assert_eq!(encode_problem(&q), f);
        let mut prefix = [0u8; MAX_DEPTH];
        prefix[..2].copy_from_slice(&[3, 23]);
        let j = Job {
            seq: 7,
            id: 5,
            prefix_len: 2,
            prefix,
            incumbent: WirePlan::NONE,
            budget_ns: 0,
        };
        let f = encode_job(&j);
        let (_, mut r) = Reader::open(&f).expect("header");
        let k = decode_job(&mut r).expect("job");
        assert_eq!((k.seq, k.id, k.prefix_len, k.prefix), (7, 5, 2, prefix));
        let x = JobResult {
            seq: 7,
            id: 5,
            worker: 99,
            best: WirePlan {
                cost: 1.25,
                moves: prefix,
                len: 2,
            },
            leaves: 10,
            leaves_skipped: 2,
            subtrees_pruned: 1,
            finished: 1,
            lower_bound: f64::NEG_INFINITY,
        };
        let f = encode_result(&x, 5);
        let (_, mut r) = Reader::open(&f).expect("header");
        let (y, ns) = decode_result(&mut r, 3).expect("result");
        assert_eq!((y.worker, y.best, y.leaves, ns), (3, x.best, 10, 5));
    }

    /// Every truncation, every single flipped byte and random garbage decode to an error or to a
    /// checked value, never a panic.
    #[test]
    fn garbage_is_refused_without_a_panic() {
        let frames = [
            encode_problem(&problem()),
            encode_job(&Job {
                seq: 1,
                id: 0,
                prefix_len: 1,
                prefix: [0; MAX_DEPTH],
                incumbent: WirePlan::NONE,
                budget_ns: 0,
            }),
        ];
        let decode = |f: &[u8]| -> Result<(), Bad> {
            let (h, mut r) = Reader::open(f)?;
            match h.kind {
                Kind::Problem => decode_problem(&mut r).map(|_| ()),
                Kind::Job => decode_job(&mut r).map(|_| ()),
                Kind::Result => decode_result(&mut r, 0).map(|_| ()),
                _ => Ok(()),
            }
        };
        for f in &frames {
            for n in 0..f.len() {
                assert!(decode(&f[..n]).is_err(), "cut at {n}");
            }
            for i in 0..f.len() {
                for x in [0x00, 0xff, 0x7f, 0x80] {
                    let mut g = f.clone();
                    g[i] = x;
                    let _ = decode(&g);
                }
            }
        }
        let mut bad = encode_problem(&problem());
        // The first estimate, γ of sensor 0, made NaN.
        let at = bad.len() - 2 * (5 + 1 + 25) * 8;
        bad[at..at + 8].copy_from_slice(&f64::NAN.to_bits().to_le_bytes());
        assert!(decode(&bad).is_err());
        let mut seed = 0x1234_5678_u64;
        for _ in 0..2000 {
            let len = (seed % 300) as usize;
            let mut g = b"FMRH\x01\x00".to_vec();
            for _ in 0..len {
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                g.push((seed >> 33) as u8);
            }
            let _ = decode(&g);
        }
    }
}
