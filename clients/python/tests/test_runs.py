"""Against real `fimrh run` processes: an observer that never reads cannot stall or change a
run; `Run.watch` follows a run to its end; the run's services carry the protocol's attributes."""

import math
import subprocess
import time

from conftest import example, finish, quick_config, run_id, start_run

import fimrh.client as fimrh_client
from fimrh.client import Measurement, Role, Run


def wait_for_services(run, names, proc, timeout=60):
    deadline = time.monotonic() + timeout
    while not all(run.exists(n) for n in names):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the run's services did not appear"
        time.sleep(0.01)


def test_a_subscriber_that_never_reads_changes_nothing(fimrh, tmp_path):
    # Past 1,024 steps, the observer's buffer is full long before the end.
    cfg = quick_config(tmp_path, steps=1500, horizon=1, starts=1, method="greedy")
    sim = tmp_path / "sim"
    subprocess.run([fimrh, "sim", str(cfg), "--out", str(sim)], check=True, capture_output=True)
    out, rid = tmp_path / "run", run_id("stall")
    proc = start_run(fimrh, cfg, out, rid, "--workers", "0")
    with Run(rid) as run:
        wait_for_services(run, ["measurements", "estimates", "moves"], proc)
        inboxes = [run.subscribe(s) for s in ("measurements", "estimates", "moves")]
        # A subscriber connects to the publishers that exist when it is made or when it looks:
        # look once, taking nothing, when every publisher is there; then never read again.
        deadline = time.monotonic() + 60
        while not all(i.publishers() >= 1 for i in inboxes):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the run's publishers did not appear"
            time.sleep(0.001)
        for i in inboxes:
            i.connect()
        log = out / "measurements.csv"
        attached_at = len(log.read_text().splitlines()) if log.exists() else 0
        code, _, err = finish(proc)
        assert code == 0, err
        held = [list(iter(i.try_recv, None)) for i in inboxes]
    assert attached_at + 1024 < 1500, f"attached at step {attached_at}: too late to fill"

    for f in ("trajectory.csv", "estimates.csv"):
        assert (sim / f).read_text() == (out / f).read_text(), f
    # What the observers hold is a run of consecutive steps, no more than their buffers, and
    # the measurements among it are the ones the run logged.
    for messages in held:
        steps = [m.step for m in messages]
        assert 1 <= len(steps) <= 1024, len(steps)
        assert steps == list(range(steps[0], steps[0] + len(steps))), steps[:3]
    logged = [[float(v) for v in line.split(",")] for line in log.read_text().splitlines()[2:]]
    assert len(logged) == 1500
    for m in held[0]:
        n = m.sensors
        got = [m.step, m.agent, *m.position, *m.rss[:n], *m.noise_var[:n]]
        assert got == logged[m.step], m.step


def test_watch_follows_a_run_to_its_end(fimrh, tmp_path):
    cfg = quick_config(tmp_path, steps=40, horizon=2)
    out, rid = tmp_path / "run", run_id("watch")
    proc = start_run(fimrh, cfg, out, rid, "--workers", "1")
    seen = []
    with Run(rid, timeout=60) as run:
        attributes = None
        for e in run.watch("estimates"):
            if attributes is None:
                attributes = run.attributes("estimates")
            seen.append((e.step, e.trace, e.sensors))
    code, _, err = finish(proc)
    assert code == 0, err
    assert seen and seen[-1][0] == 39, seen[-3:]
    assert [s for s, _, _ in seen] == sorted({s for s, _, _ in seen})
    assert all(n == 5 for _, _, n in seen)
    assert attributes["fimrh.protocol"] == str(fimrh_client.PROTOCOL_VERSION)
    assert attributes["fimrh.max_sensors"] == "64"


def test_an_observer_with_a_participant_name_is_refused():
    try:
        Run("x", node_name="fimrh-spy")
    except ValueError as e:
        assert "must not start with" in str(e)
    else:
        raise AssertionError("accepted")


# Five sensors of the model rss = K − γ log10 d (γ, K, x, y, z), inside quick.toml's box.
SENSORS = [(6.0, -20.0, -60.0, 40.0, 2.0), (8.0, -15.0, 30.0, 70.0, 5.0),
           (5.5, -25.0, 80.0, -30.0, 8.0), (7.0, -12.0, -20.0, -80.0, 1.0),
           (9.0, -28.0, 10.0, 5.0, 9.0)]


def test_an_observer_that_comes_late_is_told_what_it_missed(fimrh, tmp_path):
    # This test is the run's world, so it knows how far the run is when the watcher comes.
    steps, late = 8, 3
    cfg = quick_config(tmp_path, steps=steps, horizon=1, method="greedy")
    out, rid = tmp_path / "run", run_id("late")
    proc = start_run(fimrh, cfg, out, rid, "--world", "external", "--workers", "0")
    watcher = None
    try:
        # The run first checks that no process holds its id's services: open the world's
        # only once its estimator is up (so past that check), or the run refuses the id.
        with Run(rid, timeout=60) as probe:
            probe.wait_for("estimates")
        with Role(rid, "world", timeout=60) as world:
            measurements = world.publisher("measurements")
            moves = world.subscribe("moves")
            control = world.control()
            deadline = time.monotonic() + 60
            while measurements.subscribers() < 1 or moves.publishers() < 1:
                assert proc.poll() is None, proc.communicate()
                assert time.monotonic() < deadline, "the run did not connect"
                time.sleep(0.01)
            position = [100.0, -100.0, 50.0]
            for k in range(steps):
                if k == late:
                    watcher = started_watcher(world, proc, rid)
                m = Measurement(step=k, agent=0, sensors=len(SENSORS))
                m.position[:] = position
                for j, (gamma, kk, *s) in enumerate(SENSORS):
                    m.rss[j] = kk - gamma * math.log10(math.dist(position, s))
                    m.noise_var[j] = 3.0
                m.sent_ns = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
                measurements.send(m)
                if k + 1 == steps:
                    break
                move = moves.recv(60)
                assert (move.step, move.agent) == (k, 0)
                position = [p + d for p, d in zip(position, move.u)]
            control.wait_shutdown(60)
        code, _, err = finish(proc)
        assert code == 0, err
        wcode, wout, werr = finish(watcher)
    finally:
        for p in (proc, watcher):
            if p is not None and p.poll() is None:
                p.kill()
                p.communicate()
    assert wcode == 0, werr
    assert [int(line.split()[0]) for line in wout.splitlines()] == list(range(late, steps))
    assert "NoHistory" in werr and f"step {late};" in werr, werr
    assert "start an observer before the run" in werr, werr


def started_watcher(world, proc, rid):
    """The watch example, started now, once it subscribed to the estimates and listens for
    the run's end."""
    estimates, ctl = world._service("estimates"), world._event("control")
    subscribers = estimates.dynamic_config.number_of_subscribers
    listeners = ctl.dynamic_config.number_of_listeners
    watcher = example("watch.py", rid)
    deadline = time.monotonic() + 60
    while (estimates.dynamic_config.number_of_subscribers <= subscribers
           or ctl.dynamic_config.number_of_listeners <= listeners):
        assert watcher.poll() is None, watcher.communicate()
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the watcher did not subscribe"
        time.sleep(0.01)
    return watcher


def test_a_watch_gives_its_subscriber_back_when_it_ends(fimrh, tmp_path):
    cfg = quick_config(tmp_path, steps=400, horizon=1, starts=1, method="greedy")
    out, rid = tmp_path / "run", run_id("release")
    proc = start_run(fimrh, cfg, out, rid, "--workers", "0")
    with Run(rid, timeout=60) as run:
        watching = run.watch("estimates")
        first = next(watching)
        assert first.step == 0
        with_it = run.subscribers("estimates")
        watching.close()  # as a `break` out of the loop does, once the iterator is dropped
        assert run.subscribers("estimates") == with_it - 1
    code, _, err = finish(proc)
    assert code == 0, err


def test_a_closed_run_says_so():
    run = Run(run_id("closed"))
    run.close()
    run.close()  # a second close does nothing
    for call in (lambda: run.subscribe("estimates"), run.check_signal, lambda: run.exists("moves")):
        try:
            call()
        except fimrh_client.FimrhError as e:
            assert "is closed" in str(e), e
        else:
            raise AssertionError("a closed Run was used without an error")


def test_the_package_has_a_version():
    import fimrh

    assert fimrh_client.__version__ == fimrh.__version__ != "0+unknown"
