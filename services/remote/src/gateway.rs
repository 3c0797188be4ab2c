//! The gateway: on the coordinator's host, it serves the remote slots as ordinary worker slots.
//!
//! For remote slot k (worker index `runtime.workers + k`) it holds, while a remote worker
//! occupies the slot, an iceoryx2 node named like that worker, with the worker's subscribers (the
//! problems, the slot's jobs), on a thread of its own that forwards the jobs (and, before the
//! first job of a problem, the problem) to the remote worker over Zenoh. The remote worker's
//! answers come back on the gateway's results publisher. When the worker leaves — its liveliness
//! token goes: a killed process at once, a cut link within [`crate::net::LEASE`] — the thread
//! drops the node, and the coordinator sees that worker die and deals its jobs again, exactly as
//! for a killed local worker. A worker that comes back (the link up again) takes its slot again
//! and gets work from the next job on.

use crate::frame::{self, Kind, Reader, Writer, PROTOCOL_VERSION};
use crate::net::{self, Keys};
use crate::RemoteError;
use fimrh_core::plan::KERNEL_VERSION;
use fimrh_ipc::{
    check_signal, node, open_node, Backlog, Control, IpcError, Job, JobResult, Polling, Problem,
    Receiver, Sender,
};
use fimrh_run::{say, RunContext, ServiceError};
use std::collections::{HashMap, HashSet};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex, PoisonError};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// What the gateway did.
#[derive(Debug, Default, Clone)]
pub struct GatewayReport {
    /// Workers that joined (a rejoin after a cut counts again).
    pub joined: usize,
    /// Joins refused (a wrong secret, another version, no free slot).
    pub refused: usize,
    /// Frames from the network dropped as malformed.
    pub garbage: u64,
    /// Answers forwarded to the coordinator.
    pub results: u64,
    /// Bytes sent to remote workers (problems and jobs).
    pub bytes_out: u64,
    /// Bytes of answers received.
    pub bytes_in: u64,
    /// Each answered job's round trip, from its send to its answer's receipt on this host
    /// (seconds), and the time the worker held it (queued, then searched).
    pub round_trips: Vec<(f64, f64)>,
}

impl GatewayReport {
    /// The median round trip of a job less the time its worker held it (the link's and the
    /// forwarding's part), and the median round trip, in seconds; None without answers.
    pub fn median_overhead(&self) -> Option<(f64, f64)> {
        let median = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2).copied()
        };
        let over = median(self.round_trips.iter().map(|(r, s)| r - s).collect())?;
        let rtt = median(self.round_trips.iter().map(|(r, _)| *r).collect())?;
        Some((over, rtt))
    }
}

/// The file in the run folder that holds the secret the run made (when `pool.secret_file` is
/// not given).
pub const SECRET_FILE: &str = "pool-secret";

/// Longest wait for a worker's token after its join was accepted.
const JOIN_GRACE: Duration = Duration::from_secs(10);

#[derive(Debug)]
enum Event {
    /// An answer, and the nanoseconds its worker held the job.
    Result(JobResult, u64),
    Live {
        slot: usize,
        nonce: u64,
        alive: bool,
    },
}

/// Who holds which slot, and the joins under way.
#[derive(Debug, Default)]
struct Table {
    /// The nonce of the worker that holds each slot, and since when it waits for its token.
    slots: Vec<Option<(u64, Option<Instant>)>>,
    /// Challenges handed out and not yet answered.
    challenges: HashMap<[u8; 16], Instant>,
    /// Workers that proved the secret.
    joined: HashSet<u64>,
    refused: usize,
}

struct Shared {
    table: Mutex<Table>,
    secret: String,
    run: String,
    config_text: String,
    garbage: AtomicU64,
    bytes_out: AtomicU64,
    bytes_in: AtomicU64,
    /// When each job in flight to a remote worker was sent, on this host's clock.
    sent: Mutex<HashMap<(u64, u32), Instant>>,
}

impl Shared {
    fn table(&self) -> std::sync::MutexGuard<'_, Table> {
        self.table.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn garbage(&self, why: &str) {
        let n = self.garbage.fetch_add(1, Ordering::Relaxed);
        // Said for the first few; counted always.
        if n < 5 {
            say!("dropped a malformed frame from the network: {why}");
        }
    }
}

fn refuse(shared: &Shared, why: String) -> Vec<u8> {
    shared.table().refused += 1;
    say!("refused a remote worker: {why}");
    Writer::new(Kind::Refused).bytes(why.as_bytes()).finish()
}

/// Answer one join query.
fn join(shared: &Shared, payload: &[u8]) -> Vec<u8> {
    let (h, mut r) = match Reader::open(payload) {
        Ok(x) => x,
        Err(e) => {
            shared.garbage(&e);
            return refuse(shared, format!("not a fimrh join ({e})"));
        }
    };
    if h.version != PROTOCOL_VERSION {
        return refuse(
            shared,
            format!(
                "it speaks protocol version {}, this run speaks {PROTOCOL_VERSION}: run the \
                 same fimrh release on both hosts",
                h.version
            ),
        );
    }
    let body = (|| -> Result<Vec<u8>, String> {
        let kernel = r.u32()?;
        let nonce = r.u64()?;
        if kernel != KERNEL_VERSION {
            return Err(format!(
                "its search kernel is version {kernel}, this run's is {KERNEL_VERSION}: its \
                 plans could differ; run the same fimrh release on both hosts"
            ));
        }
        match h.kind {
            Kind::Hello => {
                r.end()?;
                let challenge: [u8; 16] = rand::random();
                let mut t = shared.table();
                t.challenges
                    .retain(|_, at| at.elapsed() < Duration::from_secs(30));
                if t.challenges.len() >= 256 {
                    return Err("too many joins under way; try again".into());
                }
                t.challenges.insert(challenge, Instant::now());
                let mut w = Writer::new(Kind::Challenge);
                w.bytes(&challenge);
                Ok(w.finish())
            }
            Kind::Proof => {
                let mut challenge = [0u8; 16];
                challenge.copy_from_slice(
                    r.bytes(16)?
                        .get(..16)
                        .ok_or_else(|| "a challenge of the wrong size".to_string())?,
                );
                let mac = r.bytes(64)?.to_vec();
                let threads = r.u32()?;
                r.end()?;
                let mut t = shared.table();
                if t.challenges.remove(&challenge).is_none() {
                    return Err("its challenge is not one this run handed out".into());
                }
                if !net::proof_matches(
                    shared.secret.as_bytes(),
                    &shared.run,
                    &challenge,
                    nonce,
                    &mac,
                ) {
                    return Err("wrong secret".into());
                }
                let slot = match t.slots.iter().position(|s| s.is_some_and(|s| s.0 == nonce)) {
                    Some(k) => k,
                    None => t.slots.iter().position(Option::is_none).ok_or_else(|| {
                        format!("all {} remote slots of this run are taken", t.slots.len())
                    })?,
                };
                t.slots[slot] = Some((nonce, Some(Instant::now())));
                t.joined.insert(nonce);
                drop(t);
                say!("a remote worker ({threads} thread(s)) joins remote slot {slot}");
                let mut w = Writer::new(Kind::Welcome);
                w.u32(slot as u32).bytes(shared.config_text.as_bytes());
                Ok(w.finish())
            }
            k => Err(format!("a {k:?} frame where a join was expected")),
        }
    })();
    match body {
        Ok(b) => b,
        Err(why) => refuse(shared, why),
    }
}

/// The secret of the run: `pool.secret_file`'s, or a fresh one written to the run folder.
fn secret(ctx: &RunContext) -> Result<String, RemoteError> {
    if let Some(p) = &ctx.config.pool.secret_file {
        return net::read_secret(p).map_err(RemoteError::Usage);
    }
    let path = ctx.out.join(SECRET_FILE);
    if let Ok(s) = net::read_secret(&path) {
        // A restarted gateway keeps the run's secret.
        return Ok(s);
    }
    let bytes: [u8; 24] = rand::random();
    let s: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
    use std::io::Write as _;
    use std::os::unix::fs::OpenOptionsExt as _;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o600)
        .open(&path)
        .map_err(|e| RemoteError::Usage(format!("cannot write {}: {e}", path.display())))?;
    writeln!(f, "{s}")
        .map_err(|e| RemoteError::Usage(format!("cannot write {}: {e}", path.display())))?;
    say!(
        "remote workers join with the secret in {} (--secret-file)",
        path.display()
    );
    Ok(s)
}

/// Run the gateway of `ctx` until the coordinator announces the end of the run.
pub fn run(ctx: &RunContext) -> Result<GatewayReport, RemoteError> {
    let pool = &ctx.config.pool;
    let remote = pool.remote;
    let first = ctx.config.runtime.workers;
    let listen = pool.listen_addr().map_err(RemoteError::Usage)?;
    let names = ctx.names();
    let keys = Keys::new(&ctx.run_id);
    let mut sent = ctx.config.clone();
    sent.pool = Default::default();
    let config_text =
        toml::to_string(&sent).map_err(|e| RemoteError::Usage(format!("the config: {e}")))?;
    let shared = Arc::new(Shared {
        table: Mutex::new(Table {
            slots: vec![None; remote],
            ..Table::default()
        }),
        secret: secret(ctx)?,
        run: ctx.run_id.clone(),
        config_text,
        garbage: AtomicU64::new(0),
        bytes_out: AtomicU64::new(0),
        bytes_in: AtomicU64::new(0),
        sent: Mutex::new(HashMap::new()),
    });
    let node = open_node("fimrh-gateway")?;
    let control = Control::open(&node, &names.control())?;
    // Counted by the coordinator like a worker's: it waits for the gateway at start.
    let problems = Receiver::<Problem>::open_with(&node, &names.problems(), Backlog::Newest)?;
    let results = Sender::<JobResult>::open(&node, &names.results())?;

    let session = zenoh::open(net::gateway_config(listen)?)
        .wait()
        .map_err(|e| RemoteError::Usage(format!("pool.listen tcp/{listen}: cannot listen: {e}")))?;
    let (tx, rx) = mpsc::channel::<Event>();
    let _token = session
        .liveliness()
        .declare_token(keys.gateway())
        .wait()
        .map_err(net::NetError::of)?;
    let s = Arc::clone(&shared);
    let _join = session
        .declare_queryable(keys.join())
        .callback(move |q| {
            let payload = q
                .payload()
                .map(|p| p.to_bytes().into_owned())
                .unwrap_or_default();
            let reply = join(&s, &payload);
            let _ = q.reply(q.key_expr().clone(), reply).wait();
        })
        .wait()
        .map_err(net::NetError::of)?;
    let t = tx.clone();
    let k2 = keys.clone();
    let _live = session
        .liveliness()
        .declare_subscriber(keys.all_workers())
        .history(true)
        .callback(move |smp| {
            if let Some((slot, nonce)) = k2.parse_worker(smp.key_expr().as_str()) {
                let alive = smp.kind() == zenoh::sample::SampleKind::Put;
                let _ = t.send(Event::Live { slot, nonce, alive });
            }
        })
        .wait()
        .map_err(net::NetError::of)?;
    let s = Arc::clone(&shared);
    let k3 = keys.clone();
    let t = tx.clone();
    let _results = session
        .declare_subscriber(keys.all_results())
        .callback(move |smp| {
            let Some(slot) = k3.parse_results(smp.key_expr().as_str()) else {
                s.garbage("an answer on an unknown key");
                return;
            };
            if slot >= remote {
                s.garbage("an answer for a slot this run does not have");
                return;
            }
            let bytes = smp.payload().to_bytes();
            s.bytes_in.fetch_add(bytes.len() as u64, Ordering::Relaxed);
            let decoded = Reader::open(&bytes).and_then(|(h, mut r)| {
                if h.version != PROTOCOL_VERSION || h.kind != Kind::Result {
                    return Err(format!("a {:?} frame of version {}", h.kind, h.version));
                }
                frame::decode_result(&mut r, (first + slot) as u32)
            });
            match decoded {
                Ok((r, ns)) => {
                    let _ = t.send(Event::Result(r, ns));
                }
                Err(e) => s.garbage(&e),
            }
        })
        .wait()
        .map_err(net::NetError::of)?;
    say!(
        "listening for {remote} remote worker(s) on tcp/{listen} (worker slots {first}..{})",
        first + remote
    );

    let mut report = GatewayReport::default();
    let mut threads: Vec<Option<SlotThread>> = (0..remote).map(|_| None).collect();
    let outcome = (|| -> Result<(), RemoteError> {
        loop {
            if control.shutdown_requested() {
                return Ok(());
            }
            check_signal(&node)?;
            while problems.try_recv()?.is_some() {}
            problems.drain_events();
            match rx.recv_timeout(Duration::from_millis(5)) {
                Ok(Event::Result(r, held_ns)) => {
                    // Only a slot that is served: an answer from a worker that left is stale.
                    let slot = r.worker as usize - first;
                    if threads.get(slot).is_some_and(Option::is_some) {
                        results.send(&r)?;
                        report.results += 1;
                    }
                    let sent = shared
                        .sent
                        .lock()
                        .unwrap_or_else(PoisonError::into_inner)
                        .remove(&(r.seq, r.id));
                    if let Some(t) = sent {
                        // Both ends of the round trip are on this host's clock; the time the
                        // worker held the job is a duration it measured on its own.
                        let rtt = t.elapsed().as_secs_f64();
                        report.round_trips.push((rtt, held_ns as f64 * 1e-9));
                    }
                }
                Ok(Event::Live { slot, nonce, alive }) => {
                    let mut t = shared.table();
                    let held = t.slots.get(slot).copied().flatten();
                    if slot >= remote {
                        continue;
                    }
                    if alive {
                        let ours = held.is_some_and(|h| h.0 == nonce)
                            || (held.is_none() && t.joined.contains(&nonce));
                        if ours && threads[slot].is_none() {
                            t.slots[slot] = Some((nonce, None));
                            drop(t);
                            threads[slot] = Some(SlotThread::start(
                                ctx,
                                first + slot,
                                session
                                    .declare_publisher(keys.slot(slot))
                                    .congestion_control(zenoh::qos::CongestionControl::Block)
                                    .express(true)
                                    .wait()
                                    .map_err(net::NetError::of)?,
                                Arc::clone(&shared),
                            ));
                            report.joined += 1;
                            say!("remote slot {slot} (worker {}) is served", first + slot);
                        }
                    } else if held.is_some_and(|h| h.0 == nonce) {
                        t.slots[slot] = None;
                        drop(t);
                        say!(
                            "the remote worker of slot {slot} (worker {}) is gone; its jobs are \
                             dealt again",
                            first + slot
                        );
                        if let Some(th) = threads[slot].take() {
                            said_stop(slot, first, th.stop());
                        }
                    }
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => return Ok(()),
            }
            // Joins whose token never came, and slot threads that failed.
            let mut t = shared.table();
            for s in t.slots.iter_mut() {
                if s.is_some_and(|(_, at)| at.is_some_and(|at| at.elapsed() > JOIN_GRACE)) {
                    *s = None;
                }
            }
            drop(t);
            for (slot, th) in threads.iter_mut().enumerate() {
                if th.as_ref().is_some_and(SlotThread::finished) {
                    if let Some(th) = th.take() {
                        said_stop(slot, first, th.stop());
                    }
                    shared.table().slots[slot] = None;
                }
            }
        }
    })();
    // The run is over (or this gateway fails): the remote workers are told, then let go.
    let end = Writer::new(Kind::End).finish();
    for (slot, th) in threads.iter_mut().enumerate() {
        if let Some(th) = th.take() {
            let _ = th.publisher.put(end.clone()).wait();
            said_stop(slot, first, th.stop());
        }
        let _ = session.put(keys.slot(slot), end.clone()).wait();
    }
    let _ = session.close().wait();
    report.refused = shared.table().refused;
    report.garbage = shared.garbage.load(Ordering::Relaxed);
    report.bytes_out = shared.bytes_out.load(Ordering::Relaxed);
    report.bytes_in = shared.bytes_in.load(Ordering::Relaxed);
    outcome.map(|()| report)
}

/// Say how a slot's service ended.
fn said_stop(slot: usize, first: usize, how: Result<usize, ServiceError>) {
    match how {
        Ok(n) => say!(
            "remote slot {slot} (worker {}): {n} job(s) forwarded while it was served",
            first + slot
        ),
        Err(e) => say!("remote slot {slot} (worker {}): {e}", first + slot),
    }
}

/// The thread that serves one remote slot: a worker's node and subscribers on this host.
struct SlotThread {
    stop: Arc<AtomicBool>,
    handle: std::thread::JoinHandle<Result<usize, ServiceError>>,
    publisher: Arc<zenoh::pubsub::Publisher<'static>>,
}

impl SlotThread {
    fn start(
        ctx: &RunContext,
        index: usize,
        publisher: zenoh::pubsub::Publisher<'static>,
        shared: Arc<Shared>,
    ) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let publisher = Arc::new(publisher);
        let (ctx, s, p) = (ctx.clone(), Arc::clone(&stop), Arc::clone(&publisher));
        let handle = std::thread::spawn(move || serve(&ctx, index, &s, &p, &shared));
        Self {
            stop,
            handle,
            publisher,
        }
    }

    fn finished(&self) -> bool {
        self.handle.is_finished()
    }

    /// Stop it; its node goes with it. The jobs it forwarded.
    fn stop(self) -> Result<usize, ServiceError> {
        self.stop.store(true, Ordering::Relaxed);
        self.handle
            .join()
            .unwrap_or_else(|_| Err(ServiceError::Protocol("a slot thread panicked".into())))
    }
}

/// Serve worker slot `index` until told to stop: forward its jobs, each problem before its
/// first job.
fn serve(
    ctx: &RunContext,
    index: usize,
    stop: &AtomicBool,
    publisher: &zenoh::pubsub::Publisher<'static>,
    shared: &Shared,
) -> Result<usize, ServiceError> {
    let names = ctx.names();
    let node = open_node(&node::worker(index))?;
    let problems = Receiver::<Problem>::open_with(&node, &names.problems(), Backlog::Newest)?;
    let jobs = Receiver::<Job>::open(&node, &names.jobs(index))?.with_polling(Polling::WhenNudged);
    let mut latest: Option<Problem> = None;
    let mut forwarded: Option<u64> = None;
    let mut jobs_sent = 0;
    let put = |bytes: Vec<u8>| -> Result<(), ServiceError> {
        shared
            .bytes_out
            .fetch_add(bytes.len() as u64, Ordering::Relaxed);
        publisher
            .put(bytes)
            .wait()
            .map_err(|e| ServiceError::Protocol(format!("cannot send to remote worker: {e}")))
    };
    loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(jobs_sent);
        }
        match jobs.wait(&node, ctx.wait(), Duration::from_millis(5), || {
            Ok(stop.load(Ordering::Relaxed) || jobs.pending()? || problems.pending()?)
        }) {
            Ok(()) | Err(IpcError::Timeout { .. }) => {}
            Err(e) => return Err(e.into()),
        }
        while let Some(p) = problems.try_recv()? {
            latest = Some(p);
        }
        problems.drain_events();
        while let Some(job) = jobs.try_recv()? {
            if let Some(p) = latest.filter(|p| p.seq == job.seq) {
                if forwarded != Some(p.seq) {
                    put(frame::encode_problem(&p))?;
                    forwarded = Some(p.seq);
                }
            }
            shared
                .sent
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .insert((job.seq, job.id), Instant::now());
            put(frame::encode_job(&job))?;
            jobs_sent += 1;
        }
    }
}
