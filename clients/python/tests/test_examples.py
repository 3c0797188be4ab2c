"""The examples, each against a real `fimrh run`: the replay world stands in for the world, the
greedy planner for the coordinator, the monitor and the watcher observe."""

import json
import subprocess

from conftest import (
    EXAMPLES,
    ROOT,
    example,
    finish,
    quick_config,
    run_id,
    start_run,
    team_config,
)

from fimrh.client import config as fconfig
from fimrh.client import flight


def test_replay_world_reproduces_a_recorded_run(fimrh, tmp_path):
    cfg = quick_config(tmp_path)
    recorded, rid = tmp_path / "recorded", run_id("rec")
    code, _, err = finish(start_run(fimrh, cfg, recorded, rid, "--workers", "0"))
    assert code == 0, err
    csv = tmp_path / "flight.csv"
    assert flight.from_measurement_log(recorded / "measurements.csv", csv) == 5
    out, rid = tmp_path / "replayed", run_id("replay")
    run = start_run(fimrh, cfg, out, rid, "--world", "external", "--workers", "0")
    world = example("replay_world.py", "--run-id", rid, "--config", str(cfg), "--flight", str(csv))
    code, _, err = finish(run)
    wcode, _, werr = finish(world)
    assert code == 0, err
    assert wcode == 0, werr
    assert "waiting up to" in err
    # The same measurements give the same estimates, bit for bit.
    for f in ("estimates.csv", "trajectory.csv"):
        assert (recorded / f).read_text() == (out / f).read_text(), f
    summary = json.loads((out / "summary.json").read_text())
    assert "loc_error" not in summary and "trace_crlb_at_truth" not in summary
    assert "truth" in summary["note"]
    assert len(summary["final_estimate"]) == 5
    assert summary["trace_crlb_at_estimate"] > 0
    assert not (out / "truth.csv").exists()


def planned_by_the_example(fimrh, cfg, out, tag):
    """`fimrh run CFG --planner external` with greedy_planner.py as its planner, both ended
    well; the planner's stderr."""
    rid = run_id(tag)
    run = start_run(fimrh, cfg, out, rid, "--planner", "external")
    planner = example("greedy_planner.py", "--run-id", rid, "--config", str(cfg))
    code, _, err = finish(run)
    pcode, _, perr = finish(planner)
    assert code == 0, err
    assert pcode == 0, perr
    return perr


def sim_greedy(fimrh, cfg, out):
    """`fimrh sim CFG --method greedy` into `out`: its trajectory.csv's text."""
    subprocess.run([fimrh, "sim", str(cfg), "--out", str(out), "--method", "greedy"], check=True,
                   capture_output=True)
    return (out / "trajectory.csv").read_text()


def test_greedy_planner_steers_the_agents(fimrh, tmp_path):
    cfg = quick_config(tmp_path, steps=20)
    out = tmp_path / "run"
    planned_by_the_example(fimrh, cfg, out, "plan")
    rows = [l.split(",") for l in (out / "trajectory.csv").read_text().splitlines()[1:]]
    assert len(rows) == 20
    deltas = fconfig.move_deltas(fconfig.load(cfg))
    for a, b in zip(rows, rows[1:]):
        d = [float(y) - float(x) for x, y in zip(a[2:], b[2:])]
        assert any(max(abs(p - q) for p, q in zip(d, m)) < 1e-9 for m in deltas), d
    summary = json.loads((out / "summary.json").read_text())
    assert summary["method"] == "external"
    assert len(summary["loc_error"]) == 5
    costs = [float(l.split(",")[1]) for l in (out / "estimator.csv").read_text().splitlines()[1:]]
    assert costs[-1] < costs[0]
    # The same greedy choice as the Rust planner's (an independent implementation).
    assert sim_greedy(fimrh, cfg, tmp_path / "sim") == (out / "trajectory.csv").read_text()


def test_greedy_planner_steers_a_team_as_sim_does(fimrh, tmp_path):
    # Two agents, sequential (the default), kept apart by a separation: what it implements.
    cfg = team_config(tmp_path, steps=12, extra="\n[envelope]\nseparation = 15.0\n")
    out = tmp_path / "run"
    perr = planned_by_the_example(fimrh, cfg, out, "team")
    assert 'note: planner.method = "dp"' in perr, perr
    trajectory = (out / "trajectory.csv").read_text()
    assert len(trajectory.splitlines()) == 1 + 2 * 12
    assert sim_greedy(fimrh, cfg, tmp_path / "sim") == trajectory


def test_monitor_draws_frames(fimrh, tmp_path):
    cfg = quick_config(tmp_path, steps=12, horizon=2)
    out, rid, frames = tmp_path / "run", run_id("mon"), tmp_path / "frames"
    monitor = example("monitor.py", "--run-id", rid, "--frames", str(frames), "--every", "3")
    assert monitor.stdout.readline().startswith("monitor: watching")  # matplotlib is loaded
    run = start_run(fimrh, cfg, out, rid, "--workers", "0")
    code, _, err = finish(run)
    mcode, _, merr = finish(monitor)
    assert code == 0, err
    assert mcode == 0, merr
    pngs = sorted(frames.glob("estimate-*.png"))
    assert pngs and all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)


def test_watch_example_prints_estimates(fimrh, tmp_path):
    cfg = quick_config(tmp_path, steps=30, horizon=3)
    out, rid = tmp_path / "run", run_id("w3")
    watcher = example("watch.py", rid)
    assert watcher.stderr.readline().startswith("watch: watching")  # before it waits
    code, _, err = finish(start_run(fimrh, cfg, out, rid, "--workers", "0"))
    wcode, wout, werr = finish(watcher)
    assert code == 0, err
    assert wcode == 0, werr
    assert wout.strip().splitlines()[-1].startswith("29 ")


def test_examples_exist():
    for name in ("replay_world.py", "greedy_planner.py", "monitor.py", "watch.py",
                 "plan_at_truth.py"):
        assert (EXAMPLES / name).exists()
    assert (ROOT / "docs" / "protocol.md").exists()


def test_plan_at_truth_reproduces_the_outside_check():
    """The in-process example: dp against greedy, both planning at the truth, over realizations
    0–29 of the paper's world. An outside check got the same by driving `fimrh plan` by hand
    with the true parameters, one process per step (medians 2,878 and 5,615; dp lower on 22 of
    30)."""
    proc = example("plan_at_truth.py")
    code, out, err = finish(proc, timeout=600)
    assert code == 0, err
    lines = out.splitlines()
    assert lines[0].startswith("    dp: median tr F⁻¹ at the truth    2878.0"), out
    assert lines[1].startswith("greedy: median tr F⁻¹ at the truth    5614.6"), out
    assert lines[2].startswith("dp ends lower on 22 of 30 realizations"), out
