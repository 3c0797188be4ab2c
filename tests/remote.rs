//! The planner pool across hosts (the `remote` feature), on two "hosts" made on this machine:
//! two network namespaces joined by a veth pair, and each process in its own mount namespace
//! with a private tmpfs on /dev/shm and /tmp/iceoryx2 (a network namespace alone does not
//! separate iceoryx2). The coordinator's side runs on host A, the remote workers on host B, and
//! the only traffic between them is on the veth addresses each test makes. Every test makes its
//! own namespaces (unique names, so tests may run at once) and removes them, and ends every
//! process it started, even when it fails. Needs root (CI runs as root) and `ip` and `unshare`.
//!
//! Each test compares the run's trajectory.csv and estimates.csv with those of `fimrh sim`
//! (byte for byte), as tests/faults.rs does.

#[path = "common.rs"]
#[allow(dead_code)]
mod common;

use common::{fimrh, quick_config, read, root, scratch, stderr};
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

const PATIENCE: Duration = Duration::from_secs(180);
const PORT: u16 = 7447;

static NEXT: AtomicUsize = AtomicUsize::new(0);

fn ip(args: &[&str]) {
    let o = Command::new("ip").args(args).output().expect("ip runs");
    assert!(o.status.success(), "ip {args:?}: {}", stderr(&o));
}

/// Two hosts: namespaces, a veth pair with an address at each end; removed on drop, with every
/// process started on them.
struct Hosts {
    ns: [String; 2],
    dev: [String; 2],
    addr: [String; 2],
    procs: Vec<Child>,
}

impl Hosts {
    fn new() -> Self {
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let id = format!("{:x}{n}", std::process::id() % 0xffff);
        let ns = [format!("frA{id}"), format!("frB{id}")];
        let dev = [format!("vrA{id}"), format!("vrB{id}")];
        // 10.<pid>.<n>.0/24: unique per test process and test.
        let net = format!("10.{}.{}", 100 + std::process::id() % 150, n % 250);
        let addr = [format!("{net}.1"), format!("{net}.2")];
        let hosts = Hosts {
            ns,
            dev,
            addr,
            procs: Vec::new(),
        };
        for ns in &hosts.ns {
            ip(&["netns", "add", ns]);
        }
        ip(&[
            "link",
            "add",
            &hosts.dev[0],
            "type",
            "veth",
            "peer",
            "name",
            &hosts.dev[1],
        ]);
        for i in 0..2 {
            ip(&["link", "set", &hosts.dev[i], "netns", &hosts.ns[i]]);
            ip(&[
                "-n",
                &hosts.ns[i],
                "addr",
                "add",
                &format!("{}/24", hosts.addr[i]),
                "dev",
                &hosts.dev[i],
            ]);
            ip(&["-n", &hosts.ns[i], "link", "set", &hosts.dev[i], "up"]);
            ip(&["-n", &hosts.ns[i], "link", "set", "lo", "up"]);
        }
        hosts
    }

    /// `tcp/<host A's address>:PORT`.
    fn endpoint(&self) -> String {
        format!("tcp/{}:{PORT}", self.addr[0])
    }

    /// Start `fimrh args…` on host `h` (0: A, 1: B) with its stderr into `log`.
    fn start(&mut self, h: usize, args: &[&str], log: &Path) -> usize {
        const HOST: &str = "mount -t tmpfs fimrh-shm /dev/shm && mkdir -p /tmp/iceoryx2 && \
                            mount -t tmpfs fimrh-iox /tmp/iceoryx2 && exec \"$@\"";
        let child = Command::new("ip")
            .args([
                "netns",
                "exec",
                &self.ns[h],
                "unshare",
                "-m",
                "--propagation",
                "private",
            ])
            .args(["sh", "-c", HOST, "_", env!("CARGO_BIN_EXE_fimrh")])
            .args(args)
            .current_dir(root())
            .stdout(Stdio::null())
            .stderr(File::create(log).expect("log file"))
            .spawn()
            .expect("a process on a host starts");
        self.procs.push(child);
        self.procs.len() - 1
    }

    /// Wait for process `i` to end; its exit code.
    fn wait(&mut self, i: usize) -> Option<i32> {
        let start = Instant::now();
        loop {
            if let Some(s) = self.procs[i].try_wait().expect("wait") {
                return s.code();
            }
            assert!(start.elapsed() < PATIENCE, "process {i} did not end");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn kill(&mut self, i: usize) {
        self.procs[i].kill().expect("SIGKILL");
        let _ = self.procs[i].wait();
    }

    /// The veth end on host B, down or up.
    fn link(&self, up: bool) {
        ip(&[
            "-n",
            &self.ns[1],
            "link",
            "set",
            &self.dev[1],
            if up { "up" } else { "down" },
        ]);
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for c in &mut self.procs {
            if c.try_wait().ok().flatten().is_none() {
                // `fimrh run` stops its processes on SIGTERM; then make sure.
                let _ = nix::sys::signal::kill(
                    nix::unistd::Pid::from_raw(c.id() as i32),
                    nix::sys::signal::Signal::SIGTERM,
                );
                let start = Instant::now();
                while c.try_wait().ok().flatten().is_none() && start.elapsed().as_secs() < 5 {
                    std::thread::sleep(Duration::from_millis(20));
                }
                let _ = c.kill();
                let _ = c.wait();
            }
        }
        for ns in &self.ns {
            // Deleting a namespace deletes its veth end, and so the pair.
            let _ = Command::new("ip").args(["netns", "del", ns]).output();
        }
    }
}

/// A test's folder: a config (quick.toml at `steps`, `horizon`), its `fimrh sim`, secrets.
struct Case {
    dir: PathBuf,
    cfg: PathBuf,
    sim: PathBuf,
    secret: PathBuf,
    run_id: String,
}

impl Case {
    fn new(name: &str, steps: usize, horizon: usize) -> Self {
        let dir = scratch(&format!("remote-{name}"));
        let cfg = quick_config(&dir, |c| {
            c.steps = steps;
            c.planner.horizon = horizon;
        });
        let sim = dir.join("sim");
        let o = fimrh(&["sim", s(&cfg), "--out", s(&sim)]);
        assert!(o.status.success(), "{}", stderr(&o));
        let secret = dir.join("secret");
        std::fs::write(&secret, "a-test-secret-1234\n").expect("secret");
        let run_id = format!("remote-{name}-{}", std::process::id());
        Self {
            dir,
            cfg,
            sim,
            secret,
            run_id,
        }
    }

    fn out(&self) -> PathBuf {
        self.dir.join("run")
    }

    fn log(&self, what: &str) -> PathBuf {
        self.dir.join(format!("{what}.log"))
    }

    /// `fimrh run` on host A with `workers` local workers and `remote` remote slots.
    fn start_run(&self, hosts: &mut Hosts, workers: usize, remote: usize, wait: bool) -> usize {
        let (w, r, ep) = (workers.to_string(), remote.to_string(), hosts.endpoint());
        let out = self.out();
        let mut args = vec![
            "run",
            s(&self.cfg),
            "--out",
            s(&out),
            "--run-id",
            &self.run_id,
            "--workers",
            &w,
            "--remote",
            &r,
            "--listen",
            &ep,
            "--secret-file",
            s(&self.secret),
            "--timeout-s",
            "60",
        ];
        if wait {
            args.push("--wait-remote");
        }
        hosts.start(0, &args, &self.log("run"))
    }

    /// `fimrh worker --join` on host B.
    fn start_worker(&self, hosts: &mut Hosts, name: &str, extra: &[&str]) -> usize {
        let ep = hosts.endpoint();
        let mut args = vec![
            "worker",
            "--join",
            &ep,
            "--run-id",
            &self.run_id,
            "--secret-file",
            s(&self.secret),
        ];
        args.extend_from_slice(extra);
        hosts.start(1, &args, &self.log(name))
    }

    fn assert_same_as_sim(&self, what: &str) {
        for f in ["trajectory.csv", "estimates.csv"] {
            assert_eq!(
                read(&self.sim.join(f)),
                read(&self.out().join(f)),
                "{what}: {f} differs from `fimrh sim`\n{}",
                read(&self.log("run"))
            );
        }
    }

    /// Steps the world has logged so far.
    fn steps(&self) -> usize {
        std::fs::read_to_string(self.out().join("measurements.csv"))
            .map(|t| t.lines().skip(2).count())
            .unwrap_or(0)
    }

    fn wait_for_steps(&self, n: usize) {
        let start = Instant::now();
        while self.steps() < n {
            assert!(
                start.elapsed() < PATIENCE,
                "the run never reached step {n}: {}",
                read(&self.log("run"))
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Wait until log `what` holds `text` `times` times.
    fn wait_for_log(&self, what: &str, text: &str, times: usize) {
        let start = Instant::now();
        loop {
            let log = std::fs::read_to_string(self.log(what)).unwrap_or_default();
            if log.matches(text).count() >= times {
                return;
            }
            assert!(
                start.elapsed() < PATIENCE,
                "{what} never said `{text}` {times} time(s):\n{log}"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// The jobs a remote worker's log says it answered.
    fn jobs_answered(&self, what: &str) -> usize {
        let log = read(&self.log(what));
        log.lines()
            .find_map(|l| {
                let (_, rest) = l.split_once("the run is over; ")?;
                rest.split_whitespace().next()?.parse().ok()
            })
            .unwrap_or_else(|| panic!("{what} did not say how many jobs it answered:\n{log}"))
    }
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// One local and one remote worker: the same output as `sim`, and the remote worker searched.
#[test]
fn one_local_and_one_remote_worker_match_sim() {
    let case = Case::new("mixed", 12, 4);
    let mut hosts = Hosts::new();
    let run = case.start_run(&mut hosts, 1, 1, true);
    let w = case.start_worker(&mut hosts, "worker", &[]);
    assert_eq!(hosts.wait(run), Some(0), "{}", read(&case.log("run")));
    assert_eq!(hosts.wait(w), Some(0), "{}", read(&case.log("worker")));
    case.assert_same_as_sim("1 local + 1 remote");
    assert!(case.jobs_answered("worker") > 0);
}

/// Only remote workers (two, on the other host): the same output as `sim`.
#[test]
fn only_remote_workers_match_sim() {
    let case = Case::new("only", 12, 4);
    let mut hosts = Hosts::new();
    let run = case.start_run(&mut hosts, 0, 2, true);
    let w0 = case.start_worker(&mut hosts, "worker-a", &["--threads", "1"]);
    let w1 = case.start_worker(&mut hosts, "worker-b", &[]);
    assert_eq!(hosts.wait(run), Some(0), "{}", read(&case.log("run")));
    assert_eq!(hosts.wait(w0), Some(0), "{}", read(&case.log("worker-a")));
    assert_eq!(hosts.wait(w1), Some(0), "{}", read(&case.log("worker-b")));
    case.assert_same_as_sim("2 remote");
    assert!(case.jobs_answered("worker-a") > 0);
    assert!(case.jobs_answered("worker-b") > 0);
}

/// A remote worker killed with SIGKILL in the middle of the run: the gateway sees its token go,
/// the coordinator deals its jobs again, and the output is that of `sim`.
#[test]
fn a_killed_remote_worker_has_its_jobs_dealt_again() {
    let case = Case::new("killed", 40, 5);
    let mut hosts = Hosts::new();
    let run = case.start_run(&mut hosts, 1, 1, true);
    let w = case.start_worker(&mut hosts, "worker", &[]);
    case.wait_for_steps(3);
    hosts.kill(w);
    assert_eq!(hosts.wait(run), Some(0), "{}", read(&case.log("run")));
    let log = read(&case.log("run"));
    assert!(
        log.contains("remote worker of slot 0 (worker 1) is gone"),
        "{log}"
    );
    assert!(log.contains("planner worker 1 died"), "{log}");
    case.assert_same_as_sim("remote worker killed");
}

/// The link taken down in the middle of the run and brought up again: the remote worker is
/// counted gone within its lease, its jobs are dealt again, it comes back by itself and is
/// served again; the output is that of `sim`.
#[test]
fn a_cut_link_is_survived_and_the_worker_comes_back() {
    let case = Case::new("link", 200, 4);
    let mut hosts = Hosts::new();
    let run = case.start_run(&mut hosts, 1, 1, true);
    let w = case.start_worker(&mut hosts, "worker", &[]);
    case.wait_for_steps(3);
    hosts.link(false);
    case.wait_for_log("run", "remote worker of slot 0 (worker 1) is gone", 1);
    hosts.link(true);
    case.wait_for_log("run", "remote slot 0 (worker 1) is served", 2);
    assert_eq!(hosts.wait(run), Some(0), "{}", read(&case.log("run")));
    assert_eq!(hosts.wait(w), Some(0), "{}", read(&case.log("worker")));
    // It got work again once it was back.
    let log = read(&case.log("run"));
    let served: Vec<usize> = log
        .lines()
        .filter_map(|l| {
            let (_, rest) = l.split_once("remote slot 0 (worker 1): ")?;
            rest.split_whitespace().next()?.parse().ok()
        })
        .collect();
    assert_eq!(served.len(), 2, "{log}");
    assert!(served[1] > 0, "no job after it came back: {log}");
    case.assert_same_as_sim("link down and up");
}

/// A worker that joins a run already going gets work from then on.
#[test]
fn a_worker_joins_mid_run() {
    let case = Case::new("join", 200, 4);
    let mut hosts = Hosts::new();
    let run = case.start_run(&mut hosts, 1, 1, false);
    case.wait_for_steps(5);
    let w = case.start_worker(&mut hosts, "worker", &[]);
    assert_eq!(hosts.wait(run), Some(0), "{}", read(&case.log("run")));
    assert_eq!(hosts.wait(w), Some(0), "{}", read(&case.log("worker")));
    let log = read(&case.log("run"));
    assert!(log.contains("joins remote slot 0"), "{log}");
    assert!(case.jobs_answered("worker") > 0);
    case.assert_same_as_sim("a worker joined mid-run");
}

/// A peer with a wrong secret, and a worker of another protocol version, are refused with a
/// clear message on both sides; the run goes on with its local worker.
#[test]
fn a_wrong_secret_and_another_version_are_refused() {
    let case = Case::new("refused", 200, 4);
    let mut hosts = Hosts::new();
    let run = case.start_run(&mut hosts, 1, 1, false);
    let wrong = case.dir.join("wrong-secret");
    std::fs::write(&wrong, "not-the-secret-at-all\n").expect("secret");
    let ep = hosts.endpoint();
    let args = [
        "worker",
        "--join",
        &ep,
        "--run-id",
        &case.run_id,
        "--secret-file",
        s(&wrong),
    ];
    let bad = hosts.start(1, &args, &case.log("bad-secret"));
    let old = case.start_worker(&mut hosts, "old-version", &["--protocol-version", "999"]);
    assert_eq!(
        hosts.wait(bad),
        Some(2),
        "{}",
        read(&case.log("bad-secret"))
    );
    assert_eq!(
        hosts.wait(old),
        Some(2),
        "{}",
        read(&case.log("old-version"))
    );
    assert!(
        read(&case.log("bad-secret")).contains("the run refused this worker: wrong secret"),
        "{}",
        read(&case.log("bad-secret"))
    );
    assert!(
        read(&case.log("old-version")).contains("protocol version 999"),
        "{}",
        read(&case.log("old-version"))
    );
    assert_eq!(hosts.wait(run), Some(0), "{}", read(&case.log("run")));
    let log = read(&case.log("run"));
    assert!(
        log.contains("refused a remote worker: wrong secret"),
        "{log}"
    );
    assert!(
        log.contains("refused a remote worker: it speaks protocol version 999"),
        "{log}"
    );
    case.assert_same_as_sim("refused peers");
}

impl Hosts {
    /// Start this test binary's [`intruder`] on host `h`: `mode`, against run `run`, for
    /// `seconds`, writing what it saw and did to `report`.
    fn start_intruder(
        &mut self,
        h: usize,
        (mode, run, seconds): (&str, &str, u32),
        report: &Path,
        log: &Path,
    ) -> usize {
        let spec = format!(
            "{mode}|{}|{run}|{seconds}|{}",
            self.endpoint(),
            report.display()
        );
        let me = std::env::current_exe().expect("the test binary");
        let child = Command::new("ip")
            .args(["netns", "exec", &self.ns[h], "unshare", "-m"])
            .args(["--propagation", "private"])
            .arg(me)
            .args(["--exact", "intruder", "--ignored", "--nocapture"])
            .env("FIMRH_INTRUDER", spec)
            .current_dir(root())
            .stdout(Stdio::null())
            .stderr(File::create(log).expect("log file"))
            .spawn()
            .expect("the intruder starts");
        self.procs.push(child);
        self.procs.len() - 1
    }
}

/// The numbers of an intruder's report (`name value` lines).
fn report_of(path: &Path) -> std::collections::HashMap<String, u64> {
    read(path)
        .lines()
        .filter_map(|l| {
            let (k, v) = l.split_once(' ')?;
            Some((k.to_string(), v.parse().ok()?))
        })
        .collect()
}

/// A peer that reaches the run's port but does not know the secret, against a run with one
/// local and one remote worker. It subscribes to every slot's jobs, declares worker tokens of
/// slot 0 (and a copy of every real one it sees), answers every job it could guess with a cost of −1e300
/// (plain, and sealed with a key of its own), and replays every frame it saw to both ends. It
/// reads no job, none of its answers is taken, and the run's output is that of `sim`. When the
/// real worker is killed, the tokens the intruder holds do not keep the slot served: the jobs
/// are dealt again.
#[test]
fn an_outsider_can_neither_read_nor_answer_jobs() {
    let case = Case::new("outsider", 40, 4);
    let mut hosts = Hosts::new();
    let report = case.dir.join("intruder.txt");
    let ilog = case.log("intruder");
    let run = case.start_run(&mut hosts, 1, 1, true);
    let intruder = hosts.start_intruder(1, ("steer", &case.run_id, 25), &report, &ilog);
    let start = Instant::now();
    while !read(&ilog).contains("intruder ready") {
        assert!(start.elapsed() < PATIENCE, "{}", read(&ilog));
        std::thread::sleep(Duration::from_millis(20));
    }
    let w = case.start_worker(&mut hosts, "worker", &[]);
    case.wait_for_steps(8);
    hosts.kill(w);
    assert_eq!(hosts.wait(run), Some(0), "{}", read(&case.log("run")));
    assert_eq!(hosts.wait(intruder), Some(0), "{}", read(&ilog));
    case.assert_same_as_sim("an outsider on the port");
    let r = report_of(&report);
    assert!(r["seen"] > 0, "the intruder saw no frame: {r:?}");
    assert_eq!(
        r["readable"], 0,
        "the intruder read a job or a problem: {r:?}"
    );
    assert!(r["forged"] > 0 && r["replayed"] > 0, "{r:?}");
    assert!(r["tokens"] > 0, "the intruder declared no token: {r:?}");
    let log = read(&case.log("run"));
    assert!(log.contains("remote slot 0 (worker 1) is served"), "{log}");
    assert!(
        log.contains("remote worker of slot 0 (worker 1) is gone"),
        "{log}"
    );
    // The forged and replayed answers were dropped, and said so only a few times.
    let dropped: u64 = log
        .lines()
        .find_map(|l| {
            let (_, rest) = l.split_once("answer(s) forwarded, ")?;
            rest.split_whitespace().next()?.parse().ok()
        })
        .unwrap_or_else(|| panic!("the gateway did not sum up: {log}"));
    assert!(dropped > 0, "nothing dropped: {r:?}\n{log}");
    assert!(
        log.matches("dropped a frame from the network").count() < 20,
        "{log}"
    );
}

/// Joins go through while an outsider holds 300 idle connections to the port, has started 300
/// joins it never finishes, and has sent 300 proofs of a wrong secret; the refusals are said a
/// few times, not 300.
#[test]
fn joins_go_through_a_flood_of_hellos_and_idle_connections() {
    let case = Case::new("flood", 12, 4);
    let mut hosts = Hosts::new();
    let report = case.dir.join("intruder.txt");
    let ilog = case.log("intruder");
    let run = case.start_run(&mut hosts, 0, 1, true);
    let intruder = hosts.start_intruder(1, ("flood", &case.run_id, 20), &report, &ilog);
    let start = Instant::now();
    while !read(&ilog).contains("intruder ready") {
        assert!(start.elapsed() < PATIENCE, "{}", read(&ilog));
        std::thread::sleep(Duration::from_millis(20));
    }
    let w = case.start_worker(&mut hosts, "worker", &["--timeout-s", "12"]);
    assert_eq!(hosts.wait(w), Some(0), "{}", read(&case.log("worker")));
    assert_eq!(hosts.wait(run), Some(0), "{}", read(&case.log("run")));
    assert_eq!(hosts.wait(intruder), Some(0), "{}", read(&ilog));
    case.assert_same_as_sim("a flood of joins");
    let r = report_of(&report);
    assert!(r["idle"] >= 200, "{r:?}");
    assert_eq!(r["challenges"], 300, "a Hello went unanswered: {r:?}");
    assert_eq!(r["refused"], 300, "a wrong proof was not refused: {r:?}");
    let log = read(&case.log("run"));
    assert!(log.contains(", 300 refused,"), "{log}");
    let said = log.matches("refused a remote worker").count();
    assert!((1..=10).contains(&said), "{said} refusal lines:\n{log}");
}

/// Pool settings are checked before anything starts: a missing, short or folder
/// `--secret-file` and a taken `--listen` port are exit 2 naming the flag; and each run into a
/// folder makes a fresh `pool-secret` of mode 0600.
#[test]
fn pool_settings_are_checked_at_start_and_each_run_has_a_fresh_secret() {
    use std::os::unix::fs::PermissionsExt as _;
    let dir = scratch("remote-settings");
    let cfg = quick_config(&dir, |c| c.steps = 3);
    let taken = std::net::TcpListener::bind("127.0.0.1:0").expect("a port");
    let port = taken.local_addr().expect("addr").port();
    let short = dir.join("short");
    std::fs::write(&short, "abc\n").expect("short secret");
    let out = dir.join("out");
    let base = |listen: String, secret: &Path| {
        let o = fimrh(&[
            "run",
            s(&cfg),
            "--out",
            s(&out),
            "--remote",
            "1",
            "--listen",
            &listen,
            "--secret-file",
            s(secret),
        ]);
        (o.status.code(), stderr(&o))
    };
    let free = || {
        let l = std::net::TcpListener::bind("127.0.0.1:0").expect("a port");
        format!("tcp/{}", l.local_addr().expect("addr"))
    };
    for (secret, says) in [
        (dir.join("missing"), "--secret-file"),
        (short.clone(), "at least 8 characters"),
        (dir.clone(), "--secret-file"),
    ] {
        let (code, err) = base(free(), &secret);
        assert_eq!(code, Some(2), "{}: {err}", secret.display());
        assert!(err.contains(says), "{}: {err}", secret.display());
        assert!(!out.join("trajectory.csv").exists(), "a run started: {err}");
    }
    let good = dir.join("good");
    std::fs::write(&good, "a-good-secret-123\n").expect("secret");
    let (code, err) = base(format!("tcp/127.0.0.1:{port}"), &good);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("--listen") && err.contains("the port is taken"),
        "{err}"
    );
    drop(taken);

    // Without --secret-file the run writes its own secret; a second run writes another.
    let run_secret = || {
        let o = fimrh(&[
            "run",
            s(&cfg),
            "--out",
            s(&out),
            "--remote",
            "1",
            "--listen",
            &free(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let p = out.join("pool-secret");
        let mode = std::fs::metadata(&p)
            .expect("pool-secret")
            .permissions()
            .mode();
        (read(&p), mode & 0o777)
    };
    let (first, mode) = run_secret();
    assert_eq!(mode, 0o600);
    std::fs::set_permissions(
        out.join("pool-secret"),
        std::fs::Permissions::from_mode(0o644),
    )
    .expect("chmod");
    let (second, mode) = run_secret();
    assert_eq!(mode, 0o600);
    assert_ne!(first, second, "the second run kept the first run's secret");
    assert!(second.trim().len() >= 32, "{second}");
}

/// The intruder that the tests above start on a host of theirs (it does nothing unless
/// `FIMRH_INTRUDER` says what to do): a Zenoh peer that knows the run's endpoint and id, and
/// not its secret.
#[test]
#[ignore = "started by other tests, on a host they make"]
fn intruder() {
    use fimrh_ipc::{JobResult, WirePlan, MAX_DEPTH};
    use fimrh_remote::frame::{self, Kind, Reader, Writer};
    use fimrh_remote::seal::{End, Session};
    use fimrh_remote::zenoh::{self, Wait};
    let Ok(spec) = std::env::var("FIMRH_INTRUDER") else {
        return;
    };
    let parts: Vec<&str> = spec.split('|').collect();
    let [mode, endpoint, run, seconds, report] = parts[..] else {
        panic!("FIMRH_INTRUDER={spec}");
    };
    let join: std::net::SocketAddr = endpoint
        .trim_start_matches("tcp/")
        .parse()
        .expect("an endpoint");
    let deadline = Instant::now() + Duration::from_secs(seconds.parse().expect("seconds"));
    let keys = fimrh_remote::net::Keys::new(run);
    let config = fimrh_remote::net::worker_config(join).expect("a config");
    let session = zenoh::open(config).wait().expect("a session");
    let ask = |frame: Vec<u8>| -> Option<Vec<u8>> {
        let replies = session
            .get(keys.join())
            .payload(frame)
            .timeout(Duration::from_secs(2))
            .wait()
            .ok()?;
        let reply = replies.recv().ok()?;
        Some(reply.result().ok()?.payload().to_bytes().into_owned())
    };
    let mut said: std::collections::BTreeMap<&str, u64> = [
        "seen",
        "readable",
        "forged",
        "replayed",
        "tokens",
        "idle",
        "challenges",
        "refused",
    ]
    .into_iter()
    .map(|k| (k, 0))
    .collect();
    match mode {
        "steer" => {
            let (tx, rx) = std::sync::mpsc::channel::<Vec<u8>>();
            let _jobs = session
                .declare_subscriber(format!("fimrh/{run}/pool/slot/*"))
                .callback(move |s| {
                    let _ = tx.send(s.payload().to_bytes().into_owned());
                })
                .wait()
                .expect("a subscriber");
            let (ttx, trx) = std::sync::mpsc::channel::<String>();
            let _live = session
                .liveliness()
                .declare_subscriber(keys.all_workers())
                .history(true)
                .callback(move |s| {
                    if s.kind() == zenoh::sample::SampleKind::Put {
                        let _ = ttx.send(s.key_expr().as_str().to_string());
                    }
                })
                .wait()
                .expect("a liveliness subscriber");
            let own = Session::new(&[0x5a; 32], End::Worker);
            let mut seen: Vec<Vec<u8>> = Vec::new();
            let mut tokens = Vec::new();
            let plain_readable = |f: &[u8]| {
                let Ok((h, mut r)) = Reader::open(f) else {
                    return false;
                };
                match h.kind {
                    Kind::Job => frame::decode_job(&mut r).is_ok_and(|j| j.seq < 1_000_000),
                    Kind::Problem => frame::decode_problem(&mut r).is_ok_and(|p| p.seq < 1_000_000),
                    _ => false,
                }
            };
            // Tokens of slot 0 for workers that never joined (a peer does not pass on another
            // peer's declarations, so it sees no real worker's token unless it is on the path).
            for nonce in 0..4 {
                if let Ok(t) = session
                    .liveliness()
                    .declare_token(keys.worker(0, nonce))
                    .wait()
                {
                    tokens.push(t);
                    *said.entry("tokens").or_default() += 1;
                }
            }
            eprintln!("intruder ready");
            while Instant::now() < deadline {
                while let Ok(f) = rx.try_recv() {
                    *said.entry("readable").or_default() += u64::from(plain_readable(&f));
                    *said.entry("seen").or_default() += 1;
                    seen.push(f);
                }
                while let Ok(k) = trx.try_recv() {
                    if let Ok(t) = session.liveliness().declare_token(k).wait() {
                        tokens.push(t);
                        *said.entry("tokens").or_default() += 1;
                    }
                }
                for seq in 0..32u64 {
                    for id in 0..4u32 {
                        let mut moves = [0u8; MAX_DEPTH];
                        moves[..4].copy_from_slice(&[12, 12, 12, 12]);
                        let x = JobResult {
                            seq,
                            id,
                            worker: 0,
                            best: WirePlan {
                                cost: -1e300,
                                moves,
                                len: 4,
                            },
                            leaves: 1,
                            leaves_skipped: 0,
                            subtrees_pruned: 0,
                            finished: 1,
                            lower_bound: -1e300,
                        };
                        let plain = frame::encode_result(&x, 0);
                        for f in [own.seal(&plain), plain] {
                            let _ = session.put(keys.results(0), f).wait();
                            *said.entry("forged").or_default() += 1;
                        }
                    }
                }
                for f in seen.iter().rev().take(16) {
                    let _ = session.put(keys.results(0), f.clone()).wait();
                    let _ = session.put(keys.slot(0), f.clone()).wait();
                    *said.entry("replayed").or_default() += 2;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
        }
        "flood" => {
            let mut idle = Vec::new();
            for _ in 0..300 {
                if let Ok(c) = std::net::TcpStream::connect_timeout(&join, Duration::from_secs(1)) {
                    idle.push(c);
                }
            }
            said.insert("idle", idle.len() as u64);
            let kernel = fimrh_core::plan::KERNEL_VERSION;
            for nonce in 0..300u64 {
                let hello = Writer::new(Kind::Hello).u32(kernel).u64(nonce).finish();
                let Some(answer) = ask(hello) else { continue };
                let Ok((h, mut r)) = Reader::open(&answer) else {
                    continue;
                };
                if h.kind != Kind::Challenge {
                    continue;
                }
                *said.entry("challenges").or_default() += 1;
                let c = r.bytes(64).expect("a challenge").to_vec();
                let mac = fimrh_remote::net::proof(b"not-the-secret", run, &c, nonce);
                let mut proof = Writer::new(Kind::Proof);
                proof.u32(kernel).u64(nonce).bytes(&c).bytes(&mac).u32(1);
                let answer = ask(proof.finish()).unwrap_or_default();
                if Reader::open(&answer).is_ok_and(|(h, _)| h.kind == Kind::Refused) {
                    *said.entry("refused").or_default() += 1;
                }
            }
            eprintln!("intruder ready");
            while Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(50));
            }
            drop(idle);
        }
        other => panic!("intruder mode {other}"),
    }
    let text: String = said.iter().map(|(k, v)| format!("{k} {v}\n")).collect();
    std::fs::write(report, text).expect("the report");
}
