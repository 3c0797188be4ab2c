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
