//! The remote worker: `fimrh worker --join tcp/HOST:PORT --run-id ID --secret-file FILE`.
//!
//! It joins the run (its versions, then the proof of the secret), gets its slot and the run's
//! config in a welcome sealed with the session's key (which proves that the run holds the
//! secret too), says it is there with sealed heartbeats and a liveliness token, and searches
//! every job of its slot in this process with the local workers' code. Every frame it takes or
//! sends after the join is sealed ([`crate::seal`]); one that is not sealed by its session is
//! dropped. It leaves when the run ends, or when the run's gateway has been
//! gone for longer than the run's `timeout_s`. A cut link is survived: Zenoh reconnects, the
//! token comes back, and the gateway serves the slot again.

use crate::frame::{self, Kind, Reader, Writer, NET_VERSION};
use crate::gateway::BEAT_EVERY;
use crate::net::{self, Keys, CHALLENGE};
use crate::seal::{End, Session};
use crate::RemoteError;
use fimrh_core::config::Config;
use fimrh_core::plan::KERNEL_VERSION;
use fimrh_core::settings::plan_nodes;
use fimrh_planner::job::Prepared;
use fimrh_run::say;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// How to join.
#[derive(Debug, Clone)]
pub struct JoinOptions {
    /// The run's endpoint.
    pub join: SocketAddr,
    /// The run id.
    pub run_id: String,
    /// The run's secret.
    pub secret: String,
    /// Threads that search each job.
    pub threads: usize,
    /// How long to look for the run before giving up.
    pub timeout: Duration,
    /// The protocol version this worker claims (this build's; another only in tests).
    pub protocol_version: u16,
}

/// What a remote worker did.
#[derive(Debug, Clone, Default)]
pub struct WorkerReport {
    /// The slot it held.
    pub slot: usize,
    /// Jobs answered.
    pub jobs: usize,
    /// Frames dropped as malformed.
    pub garbage: usize,
    /// Seconds spent searching jobs.
    pub search_seconds: f64,
}

enum Msg {
    /// A frame, and when it arrived.
    Frame(Vec<u8>, Instant),
    Gateway(bool),
}

/// Ask the gateway once; None if nobody answered.
fn ask(
    session: &zenoh::Session,
    key: &str,
    frame: Vec<u8>,
) -> Result<Option<Vec<u8>>, RemoteError> {
    let replies = session
        .get(key)
        .payload(frame)
        .timeout(Duration::from_secs(2))
        .wait()
        .map_err(net::NetError::of)?;
    while let Ok(reply) = replies.recv() {
        if let Ok(sample) = reply.result() {
            return Ok(Some(sample.payload().to_bytes().into_owned()));
        }
    }
    Ok(None)
}

/// Ask until the run answers (it may not have started yet, or its port may be crowded), for at
/// most `until`, waiting longer after each try (0.2 s, doubling, at most 2 s).
fn ask_run(
    session: &zenoh::Session,
    opts: &JoinOptions,
    key: &str,
    frame: Vec<u8>,
    until: Instant,
) -> Result<(Kind, Vec<u8>), RemoteError> {
    let mut pause = Duration::from_millis(200);
    loop {
        if let Some(answer) = ask(session, key, frame.clone())? {
            let (h, _) = Reader::open(&answer).map_err(|e| {
                RemoteError::Lost(format!(
                    "the run at tcp/{} answered garbage: {e}",
                    opts.join
                ))
            })?;
            return Ok((h.kind, answer));
        }
        if Instant::now() >= until {
            return Err(RemoteError::Lost(format!(
                "no run {} answered at tcp/{} within {:.0} s",
                opts.run_id,
                opts.join,
                opts.timeout.as_secs_f64()
            )));
        }
        std::thread::sleep(pause.min(until.saturating_duration_since(Instant::now())));
        pause = (pause * 2).min(Duration::from_secs(2));
    }
}

/// Sends a sealed heartbeat every [`BEAT_EVERY`] until dropped.
struct Heartbeat {
    stop: Arc<AtomicBool>,
    handle: Option<std::thread::JoinHandle<()>>,
}

impl Heartbeat {
    fn start(session: zenoh::Session, key: String, sealed: Arc<Session>) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let s = Arc::clone(&stop);
        let beat = Writer::new(Kind::Heartbeat).finish();
        let handle = std::thread::spawn(move || {
            while !s.load(Ordering::Relaxed) {
                // Dropped, never queued, while the link is down.
                let _ = session
                    .put(&key, sealed.seal(&beat))
                    .congestion_control(zenoh::qos::CongestionControl::Drop)
                    .express(true)
                    .wait();
                std::thread::sleep(BEAT_EVERY);
            }
        });
        Self {
            stop,
            handle: Some(handle),
        }
    }
}

impl Drop for Heartbeat {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

fn refused(answer: &[u8]) -> RemoteError {
    let why = Reader::open(answer)
        .and_then(|(_, mut r)| r.text(4096))
        .unwrap_or_else(|e| e);
    RemoteError::Usage(format!("the run refused this worker: {why}"))
}

/// Join the run of `opts` and work for it until it ends.
pub fn run(opts: &JoinOptions) -> Result<WorkerReport, RemoteError> {
    let keys = Keys::new(&opts.run_id);
    let session = zenoh::open(net::worker_config(opts.join)?)
        .wait()
        .map_err(net::NetError::of)?;
    let nonce: u64 = rand::random();
    let until = Instant::now() + opts.timeout;
    let hello = |kind| {
        let mut w = Writer::with_version(kind, opts.protocol_version);
        w.u32(KERNEL_VERSION).u64(nonce);
        w
    };
    let (kind, answer) = ask_run(
        &session,
        opts,
        &keys.join(),
        hello(Kind::Hello).finish(),
        until,
    )?;
    if kind != Kind::Challenge {
        return Err(refused(&answer));
    }
    let challenge: [u8; CHALLENGE] = Reader::open(&answer)
        .and_then(|(_, mut r)| {
            let b = r.bytes(CHALLENGE)?;
            b.try_into().map_err(|_| "a short challenge".to_string())
        })
        .map_err(|e| RemoteError::Lost(format!("the run's challenge: {e}")))?;
    let mac = net::proof(opts.secret.as_bytes(), &opts.run_id, &challenge, nonce);
    let mut proof = hello(Kind::Proof);
    proof.bytes(&challenge).bytes(&mac).u32(opts.threads as u32);
    let (kind, answer) = ask_run(&session, opts, &keys.join(), proof.finish(), until)?;
    if kind != Kind::Welcome {
        return Err(refused(&answer));
    }
    let key = net::session_key(opts.secret.as_bytes(), &opts.run_id, &challenge, nonce);
    let sealed = Arc::new(Session::new(&key, End::Worker));
    let (_, welcome) = sealed.open(&answer).map_err(|e| {
        RemoteError::Lost(format!(
            "the run at tcp/{} sent a welcome it could not have made with this secret ({e})",
            opts.join
        ))
    })?;
    let (slot, config) = Ok::<_, String>(Reader::body(&welcome))
        .and_then(|mut r| {
            let slot = r.u32()? as usize;
            let text = r.text(frame::MAX_FRAME)?;
            r.end()?;
            Ok((slot, text))
        })
        .map_err(|e| RemoteError::Lost(format!("the run's welcome: {e}")))?;
    let config = Config::from_toml(&config)
        .map_err(|e| RemoteError::Lost(format!("the run's config is not valid here: {e}")))?;
    let worker = (config.runtime.workers + slot) as u32;

    let (tx, rx) = mpsc::channel::<Msg>();
    let t = tx.clone();
    let _jobs = session
        .declare_subscriber(keys.slot(slot))
        .callback(move |s| {
            let _ = t.send(Msg::Frame(
                s.payload().to_bytes().into_owned(),
                Instant::now(),
            ));
        })
        .wait()
        .map_err(net::NetError::of)?;
    let t = tx.clone();
    let _gateway = session
        .liveliness()
        .declare_subscriber(keys.gateway())
        .history(true)
        .callback(move |s| {
            let _ = t.send(Msg::Gateway(s.kind() == zenoh::sample::SampleKind::Put));
        })
        .wait()
        .map_err(net::NetError::of)?;
    let results = session
        .declare_publisher(keys.results(slot))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .express(true)
        .wait()
        .map_err(net::NetError::of)?;
    // The gateway serves the slot from the first heartbeat on, and by then the subscriber above
    // is declared (declarations travel in order). The token tells the gateway at once when this
    // process or its link goes.
    let _beat = Heartbeat::start(session.clone(), keys.results(slot), Arc::clone(&sealed));
    let _token = session
        .liveliness()
        .declare_token(keys.worker(slot, nonce))
        .wait()
        .map_err(net::NetError::of)?;
    say!(
        "joined run {} at tcp/{} as worker {worker} (remote slot {slot}) with {} thread(s)",
        opts.run_id,
        opts.join,
        opts.threads
    );
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.threads.max(1))
        .build()
        .map_err(|e| fimrh_run::ServiceError::ThreadPool(e.to_string()))?;
    let patience = config.runtime.timeout();
    let mut report = WorkerReport {
        slot,
        ..WorkerReport::default()
    };
    let mut current: Option<Prepared> = None;
    let mut gone_since: Option<Instant> = None;
    let drop_frame = |report: &mut WorkerReport, why: &str| {
        report.garbage += 1;
        if report.garbage <= 5 {
            say!("dropped a frame from the run: {why}");
        }
    };
    loop {
        let msg = match rx.recv_timeout(Duration::from_millis(200)) {
            Ok(m) => m,
            Err(mpsc::RecvTimeoutError::Timeout) => {
                if gone_since.is_some_and(|t| t.elapsed() > patience) {
                    return Err(RemoteError::Lost(format!(
                        "the run {} at tcp/{} has been gone for {:.0} s",
                        opts.run_id,
                        opts.join,
                        patience.as_secs_f64()
                    )));
                }
                continue;
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => return Ok(report),
        };
        let (bytes, arrived) = match msg {
            Msg::Gateway(true) => {
                gone_since = None;
                continue;
            }
            Msg::Gateway(false) => {
                gone_since.get_or_insert_with(Instant::now);
                continue;
            }
            Msg::Frame(b, at) => (b, at),
        };
        let (h, body) = match sealed.open(&bytes) {
            Ok(x) => x,
            Err(e) => {
                drop_frame(&mut report, &e);
                continue;
            }
        };
        let mut r = Reader::body(&body);
        if h.version != NET_VERSION {
            drop_frame(
                &mut report,
                &format!("a frame of protocol version {}", h.version),
            );
            continue;
        }
        match h.kind {
            Kind::End => {
                say!("the run is over; {} job(s) answered", report.jobs);
                return Ok(report);
            }
            Kind::Problem => match frame::decode_problem(&mut r) {
                Ok(p) if p.sensors as usize != plan_nodes(&config) => {
                    drop_frame(&mut report, &format!("a problem of {} nodes", p.sensors));
                }
                Ok(p) if current.as_ref().is_some_and(|c| c.seq >= p.seq) => {}
                Ok(p) => match Prepared::new(&config, &p) {
                    Ok(c) => current = Some(c),
                    Err(e) => drop_frame(&mut report, &format!("problem {}: {e}", p.seq)),
                },
                Err(e) => drop_frame(&mut report, &e),
            },
            Kind::Job => {
                let job = match frame::decode_job(&mut r) {
                    Ok(j) => j,
                    Err(e) => {
                        drop_frame(&mut report, &e);
                        continue;
                    }
                };
                let Some(c) = current.as_ref().filter(|c| c.seq == job.seq) else {
                    // A job of a search that has ended (or whose problem never came: the
                    // coordinator deals it again elsewhere).
                    continue;
                };
                let depth = c.depth();
                let inc = job.incumbent.len as usize;
                if job.prefix_len as usize >= depth || (inc != 0 && inc != depth) {
                    drop_frame(
                        &mut report,
                        &format!(
                            "a job of prefix {} for a tree of depth {depth}",
                            job.prefix_len
                        ),
                    );
                    continue;
                }
                let t0 = Instant::now();
                let answer = c.answer(&job, worker, opts.threads, &pool)?;
                report.search_seconds += t0.elapsed().as_secs_f64();
                // From the job's arrival to its answer's send: the part of the job's round
                // trip spent on this host (queued behind another job, then searched).
                let ns = u64::try_from(arrived.elapsed().as_nanos()).unwrap_or(u64::MAX);
                results
                    .put(sealed.seal(&frame::encode_result(&answer, ns)))
                    .wait()
                    .map_err(net::NetError::of)?;
                report.jobs += 1;
            }
            k => drop_frame(&mut report, &format!("a {k:?} frame")),
        }
    }
}
