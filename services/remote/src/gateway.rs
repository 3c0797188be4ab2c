//! The gateway: on the coordinator's host, it serves the remote slots as ordinary worker slots.
//!
//! For remote slot k (worker index `runtime.workers + k`) it holds, while a remote worker
//! occupies the slot, an iceoryx2 node named like that worker, with the worker's subscribers (the
//! problems, the slot's jobs), on a thread of its own that forwards the jobs (and, before the
//! first job of a problem, the problem) to the remote worker over Zenoh. The remote worker's
//! answers come back on the gateway's results publisher.
//!
//! Only a worker that proved the secret is served, and only through its session: every frame
//! after the join is sealed with the session's key ([`crate::seal`]), so a peer that merely
//! reaches the port can neither read a job nor answer one. A slot is served from the worker's
//! first sealed heartbeat on. It is let go when the worker's liveliness token goes (a killed
//! process at once, a cut link within [`crate::net::LEASE`]) or when its heartbeats stop for
//! [`BEAT_LEASE`] (a token alone proves nothing: anyone may declare one). The thread then drops
//! the node, and the coordinator sees that worker die and deals its jobs again, exactly as for a
//! killed local worker. A worker that comes back (the link up again) takes its slot again and
//! gets work from the next job on.
//!
//! Joins cost the gateway nothing to start: a challenge carries its own tag and time
//! ([`crate::net::challenge`]), so no number of Hello frames can fill a table and keep a rightful
//! worker out. Refusals and dropped frames are said a few times, then summed up at most every
//! [`QUIET`].

use crate::frame::{self, Kind, Reader, Writer, NET_VERSION};
use crate::net::{self, Keys, CHALLENGE};
use crate::seal::{End, Session};
use crate::RemoteError;
use fimrh_core::plan::KERNEL_VERSION;
use fimrh_ipc::{
    check_signal, node, open_node, Backlog, Control, IpcError, Job, JobResult, Polling, Problem,
    Receiver, Sender,
};
use fimrh_run::{say, RunContext, ServiceError};
use std::collections::HashMap;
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
    /// Frames from the network dropped: malformed, not sealed by a joined worker's session, or
    /// replayed.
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
/// not given). A new run removes it first ([`fimrh_run::dir::RUN_FILES`]), so each run makes a
/// fresh one; a gateway restarted within the run keeps it.
pub const SECRET_FILE: &str = fimrh_run::dir::POOL_SECRET;

/// Longest wait for a worker's first heartbeat after its join was accepted.
const JOIN_GRACE: Duration = Duration::from_secs(10);
/// How long a challenge may be answered.
const CHALLENGE_LIFE: Duration = Duration::from_secs(30);
/// How often a remote worker says it is still there.
pub const BEAT_EVERY: Duration = Duration::from_millis(100);
/// How long a served slot may go without a heartbeat before it is let go.
pub const BEAT_LEASE: Duration = Duration::from_secs(2);
/// At most one summary line of refusals (and one of dropped frames) in this time.
pub const QUIET: Duration = Duration::from_secs(10);
/// The largest answer or heartbeat frame taken (an answer is under 200 bytes).
const MAX_ANSWER: usize = 4096;

#[derive(Debug)]
enum Event {
    /// An answer from the worker `nonce`, and the nanoseconds it held the job.
    Result(u64, JobResult, u64),
    /// A heartbeat of the worker `nonce` in `slot`.
    Beat { slot: usize, nonce: u64 },
    /// A worker's liveliness token went.
    Gone { slot: usize, nonce: u64 },
}

/// A worker that proved the secret: the slot it was given and the gateway's end of its session.
#[derive(Debug)]
struct Joined {
    slot: usize,
    session: Arc<Session>,
}

/// Who holds which slot, and the joins so far.
#[derive(Debug, Default)]
struct Table {
    /// The nonce of the worker that holds each slot, and since when it waits for its first
    /// heartbeat (None once it is served).
    slots: Vec<Option<(u64, Option<Instant>)>>,
    /// Challenges whose proof was taken, and when: a challenge opens one session only. Only a
    /// proof of the secret adds one.
    used: HashMap<[u8; CHALLENGE], Instant>,
    /// Workers that proved the secret, by nonce.
    joined: HashMap<u64, Joined>,
    refused: usize,
}

/// Says the first few lines of a kind, then at most one in [`QUIET`], with the count of those it
/// did not say.
#[derive(Debug, Default)]
struct Quiet {
    said: u32,
    held: u64,
    last: Option<Instant>,
}

impl Quiet {
    const FIRST: u32 = 5;

    fn say(&mut self, line: impl FnOnce() -> String) {
        if self.said < Self::FIRST {
            self.said += 1;
            self.last = Some(Instant::now());
            say!("{}", line());
            return;
        }
        if self.last.is_some_and(|t| t.elapsed() < QUIET) {
            self.held += 1;
            return;
        }
        say!(
            "{} ({} more like it not shown since the last)",
            line(),
            self.held
        );
        self.held = 0;
        self.last = Some(Instant::now());
    }
}

struct Shared {
    table: Mutex<Table>,
    secret: String,
    run: String,
    config_text: String,
    /// The key of this gateway's challenges, and the start of its clock.
    challenge_key: [u8; 32],
    born: Instant,
    garbage: AtomicU64,
    bytes_out: AtomicU64,
    bytes_in: AtomicU64,
    /// When each job in flight to a remote worker was sent, on this host's clock.
    sent: Mutex<HashMap<(u64, u32), Instant>>,
    said_refused: Mutex<Quiet>,
    said_garbage: Mutex<Quiet>,
}

impl Shared {
    fn table(&self) -> std::sync::MutexGuard<'_, Table> {
        self.table.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn garbage(&self, why: &str) {
        self.garbage.fetch_add(1, Ordering::Relaxed);
        self.said_garbage
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .say(|| format!("dropped a frame from the network: {why}"));
    }

    fn now_ms(&self) -> u64 {
        u64::try_from(self.born.elapsed().as_millis()).unwrap_or(u64::MAX)
    }

    /// The worker (its nonce) whose session sealed `frame`, which came on slot `slot`'s answers,
    /// and the frame opened.
    fn open(&self, slot: usize, frame: &[u8]) -> Result<(u64, frame::Header, Vec<u8>), String> {
        if frame.len() > MAX_ANSWER {
            return Err(format!(
                "an answer of {} bytes (at most {MAX_ANSWER})",
                frame.len()
            ));
        }
        let sessions: Vec<(u64, Arc<Session>)> = self
            .table()
            .joined
            .iter()
            .filter(|(_, j)| j.slot == slot)
            .map(|(n, j)| (*n, Arc::clone(&j.session)))
            .collect();
        let mut why = format!("an answer on slot {slot}, which no worker joined");
        for (nonce, s) in sessions {
            match s.open(frame) {
                Ok((h, body)) => return Ok((nonce, h, body)),
                Err(e) => why = format!("slot {slot}: {e}"),
            }
        }
        Err(why)
    }
}

fn refuse(shared: &Shared, why: String) -> Vec<u8> {
    shared.table().refused += 1;
    shared
        .said_refused
        .lock()
        .unwrap_or_else(PoisonError::into_inner)
        .say(|| format!("refused a remote worker: {why}"));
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
    if h.version != NET_VERSION {
        return refuse(
            shared,
            format!(
                "it speaks protocol version {}, this run speaks {NET_VERSION}: run the \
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
                let challenge = net::challenge(&shared.challenge_key, shared.now_ms(), nonce);
                let mut w = Writer::new(Kind::Challenge);
                w.bytes(&challenge);
                Ok(w.finish())
            }
            Kind::Proof => {
                let challenge: [u8; CHALLENGE] = r
                    .bytes(CHALLENGE)?
                    .try_into()
                    .map_err(|_| "a challenge of the wrong size".to_string())?;
                let mac = r.bytes(64)?.to_vec();
                let threads = r.u32()?;
                r.end()?;
                let made = net::challenge_made(&shared.challenge_key, &challenge, nonce)
                    .ok_or("its challenge is not one this run handed out")?;
                let life = u64::try_from(CHALLENGE_LIFE.as_millis()).unwrap_or(u64::MAX);
                if shared.now_ms().saturating_sub(made) > life {
                    return Err(format!(
                        "its challenge is more than {} s old; join again",
                        CHALLENGE_LIFE.as_secs()
                    ));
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
                let mut t = shared.table();
                t.used.retain(|_, at| at.elapsed() <= CHALLENGE_LIFE);
                if t.used.contains_key(&challenge) {
                    return Err("its challenge was answered already (a replayed join)".into());
                }
                let slot = match t.slots.iter().position(|s| s.is_some_and(|s| s.0 == nonce)) {
                    Some(k) => k,
                    None => t.slots.iter().position(Option::is_none).ok_or_else(|| {
                        format!("all {} remote slots of this run are taken", t.slots.len())
                    })?,
                };
                t.used.insert(challenge, Instant::now());
                t.slots[slot] = Some((nonce, Some(Instant::now())));
                let key =
                    net::session_key(shared.secret.as_bytes(), &shared.run, &challenge, nonce);
                let session = Arc::new(Session::new(&key, End::Gateway));
                t.joined.insert(
                    nonce,
                    Joined {
                        slot,
                        session: Arc::clone(&session),
                    },
                );
                drop(t);
                say!("a remote worker ({threads} thread(s)) joins remote slot {slot}");
                let mut w = Writer::new(Kind::Welcome);
                w.u32(slot as u32).bytes(shared.config_text.as_bytes());
                Ok(session.seal(&w.finish()))
            }
            k => Err(format!("a {k:?} frame where a join was expected")),
        }
    })();
    match body {
        Ok(b) => b,
        Err(why) => refuse(shared, why),
    }
}

/// The secret of the run: `pool.secret_file`'s, or the run folder's [`SECRET_FILE`], made fresh
/// (mode 0600) by the first gateway of the run and kept by a restarted one.
fn secret(ctx: &RunContext) -> Result<String, RemoteError> {
    if let Some(p) = &ctx.config.pool.secret_file {
        return net::read_secret(p).map_err(RemoteError::Usage);
    }
    let path = ctx.out.join(SECRET_FILE);
    if let Ok(s) = net::read_secret(&path) {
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
        challenge_key: rand::random(),
        born: Instant::now(),
        garbage: AtomicU64::new(0),
        bytes_out: AtomicU64::new(0),
        bytes_in: AtomicU64::new(0),
        sent: Mutex::new(HashMap::new()),
        said_refused: Mutex::new(Quiet::default()),
        said_garbage: Mutex::new(Quiet::default()),
    });
    let node = open_node(node::GATEWAY)?;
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
        .callback(move |smp| {
            if smp.kind() == zenoh::sample::SampleKind::Delete {
                if let Some((slot, nonce)) = k2.parse_worker(smp.key_expr().as_str()) {
                    let _ = t.send(Event::Gone { slot, nonce });
                }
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
            let event = s.open(slot, &bytes).and_then(|(nonce, h, body)| {
                let mut r = Reader::body(&body);
                match (h.version, h.kind) {
                    (NET_VERSION, Kind::Result) => {
                        let (x, ns) = frame::decode_result(&mut r, (first + slot) as u32)?;
                        Ok(Event::Result(nonce, x, ns))
                    }
                    (NET_VERSION, Kind::Heartbeat) => {
                        r.end()?;
                        Ok(Event::Beat { slot, nonce })
                    }
                    (v, k) => Err(format!("a {k:?} frame of version {v}")),
                }
            });
            match event {
                Ok(e) => {
                    let _ = t.send(e);
                }
                Err(e) => s.garbage(&e),
            }
        })
        .wait()
        .map_err(net::NetError::of)?;
    say!(
        "listening for {remote} remote worker(s) on tcp/{listen} ({})",
        slot_range(first, remote)
    );

    let mut report = GatewayReport::default();
    let mut threads: Vec<Option<SlotThread>> = (0..remote).map(|_| None).collect();
    let mut beats: Vec<Instant> = vec![Instant::now(); remote];
    let gone = |t: &mut Table, threads: &mut [Option<SlotThread>], slot: usize, why: &str| {
        t.slots[slot] = None;
        if let Some(th) = threads[slot].take() {
            say!(
                "the remote worker of slot {slot} (worker {}) is gone ({why}); its jobs are \
                 dealt again",
                first + slot
            );
            said_stop(slot, first, th.stop());
        }
    };
    let outcome = (|| -> Result<(), RemoteError> {
        loop {
            if control.shutdown_requested() {
                return Ok(());
            }
            check_signal(&node)?;
            while problems.try_recv()?.is_some() {}
            problems.drain_events();
            match rx.recv_timeout(Duration::from_millis(5)) {
                Ok(Event::Result(nonce, r, held_ns)) => {
                    // Only from the worker that is served in that slot: an answer from a worker
                    // that left is stale.
                    let slot = r.worker as usize - first;
                    let holder = shared.table().slots.get(slot).copied().flatten();
                    if threads.get(slot).is_some_and(Option::is_some)
                        && holder.is_some_and(|h| h.0 == nonce)
                    {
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
                Ok(Event::Beat { slot, nonce }) => {
                    let mut t = shared.table();
                    let held = t.slots[slot];
                    let ours = held.is_some_and(|h| h.0 == nonce)
                        || (held.is_none() && t.joined.get(&nonce).is_some_and(|j| j.slot == slot));
                    if ours {
                        beats[slot] = Instant::now();
                    }
                    let sealed = t.joined.get(&nonce).map(|j| Arc::clone(&j.session));
                    if let (true, true, Some(sealed)) = (ours, threads[slot].is_none(), sealed) {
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
                            sealed,
                            Arc::clone(&shared),
                        ));
                        report.joined += 1;
                        say!("remote slot {slot} (worker {}) is served", first + slot);
                    }
                }
                Ok(Event::Gone { slot, nonce }) => {
                    let mut t = shared.table();
                    if t.slots
                        .get(slot)
                        .copied()
                        .flatten()
                        .is_some_and(|h| h.0 == nonce)
                    {
                        gone(&mut t, &mut threads, slot, "its token went");
                    }
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {}
                Err(mpsc::RecvTimeoutError::Disconnected) => return Ok(()),
            }
            // Joins whose first heartbeat never came, served slots gone silent, and slot
            // threads that failed.
            let mut t = shared.table();
            for slot in 0..remote {
                match t.slots[slot] {
                    Some((_, Some(at))) if at.elapsed() > JOIN_GRACE => t.slots[slot] = None,
                    Some((_, None)) if beats[slot].elapsed() > BEAT_LEASE => {
                        gone(&mut t, &mut threads, slot, "its heartbeats stopped");
                    }
                    _ => {}
                }
                if threads[slot].as_ref().is_some_and(SlotThread::finished) {
                    if let Some(th) = threads[slot].take() {
                        said_stop(slot, first, th.stop());
                    }
                    t.slots[slot] = None;
                }
            }
        }
    })();
    // The run is over (or this gateway fails): every worker that joined is told, then let go.
    let end = Writer::new(Kind::End).finish();
    for (slot, th) in threads.iter_mut().enumerate() {
        if let Some(th) = th.take() {
            said_stop(slot, first, th.stop());
        }
    }
    for j in shared.table().joined.values() {
        let _ = session.put(keys.slot(j.slot), j.session.seal(&end)).wait();
    }
    let _ = session.close().wait();
    report.refused = shared.table().refused;
    report.garbage = shared.garbage.load(Ordering::Relaxed);
    report.bytes_out = shared.bytes_out.load(Ordering::Relaxed);
    report.bytes_in = shared.bytes_in.load(Ordering::Relaxed);
    outcome.map(|()| report)
}

/// "worker slot 2" or "worker slots 2 to 4".
fn slot_range(first: usize, remote: usize) -> String {
    match remote {
        1 => format!("worker slot {first}"),
        n => format!("worker slots {first} to {}", first + n - 1),
    }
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
}

impl SlotThread {
    fn start(
        ctx: &RunContext,
        index: usize,
        publisher: zenoh::pubsub::Publisher<'static>,
        sealed: Arc<Session>,
        shared: Arc<Shared>,
    ) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let (ctx, s) = (ctx.clone(), Arc::clone(&stop));
        let handle =
            std::thread::spawn(move || serve(&ctx, index, &s, &publisher, &sealed, &shared));
        Self { stop, handle }
    }

    fn finished(&self) -> bool {
        self.handle.is_finished()
    }

    /// Stop it; its node goes with it. The jobs it forwarded.
    fn stop(self) -> Result<usize, ServiceError> {
        self.stop.store(true, Ordering::Relaxed);
        self.handle
            .join()
            .unwrap_or_else(|_| Err(ServiceError::Panicked("a slot thread")))
    }
}

/// Serve worker slot `index` until told to stop: forward its jobs, each problem before its
/// first job.
fn serve(
    ctx: &RunContext,
    index: usize,
    stop: &AtomicBool,
    publisher: &zenoh::pubsub::Publisher<'static>,
    sealed: &Session,
    shared: &Shared,
) -> Result<usize, ServiceError> {
    let names = ctx.names();
    let node = open_node(&node::worker(index))?;
    let problems = Receiver::<Problem>::open_with(&node, &names.problems(), Backlog::Newest)?;
    let jobs = Receiver::<Job>::open(&node, &names.jobs(index))?.with_polling(Polling::WhenNudged);
    let mut latest: Option<Problem> = None;
    let mut forwarded: Option<u64> = None;
    let mut jobs_sent = 0;
    let put = |plain: Vec<u8>| -> Result<(), ServiceError> {
        let bytes = sealed.seal(&plain);
        shared
            .bytes_out
            .fetch_add(bytes.len() as u64, Ordering::Relaxed);
        publisher
            .put(bytes)
            .wait()
            .map_err(|cause| ServiceError::RemoteSend { cause })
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
