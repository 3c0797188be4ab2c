"""Against real `fimrh run` processes: an observer that never reads cannot stall or change a
run; `Run.watch` follows a run to its end; the run's services carry the protocol's attributes."""

import subprocess
import time

from conftest import finish, quick_config, run_id, start_run

import fimrh_client
from fimrh_client import Run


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
