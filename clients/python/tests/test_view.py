"""The Rerun view (fimrh.view), written to .rrd files and read back: what a simulation in process
and a live run log, against the runs' own numbers and an independent numpy uncertainty."""

import threading
import time

import numpy as np
import pytest

import fimrh

rerun = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

from conftest import fimrh_bin, finish, quick_config, run_id, start_run  # noqa: E402

from fimrh import view  # noqa: E402


def read(path):
    """entity -> {step (None: static): {column: value}} of an .rrd file."""
    rows = {}
    for chunk in RrdReader(str(path)).stream():
        batch = chunk.to_record_batch()
        names = batch.schema.names
        steps = batch.column("step").to_pylist() if "step" in names else [None] * batch.num_rows
        for name in names:
            if ":" not in name:
                continue
            for step, value in zip(steps, batch.column(name).to_pylist()):
                rows.setdefault(chunk.entity_path, {}).setdefault(step, {})[name] = value
    return rows


def marginal_covariance(params, noise_var, positions, prior):
    """The position block of F⁻¹, F from the model's gradient written here with numpy."""
    out = []
    for j, (gamma, _k, *s) in enumerate(params):
        diff = positions - np.array(s)
        d2 = (diff**2).sum(axis=1)
        g = np.column_stack(
            [-0.5 * np.log10(d2), np.ones(len(d2)), gamma * diff / (d2[:, None] * np.log(10))]
        )
        f = g.T @ g / noise_var[j] + prior
        out.append(np.linalg.inv(f)[2:5, 2:5])
    return out


def rotation(q):
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_a_simulation_is_logged_step_by_step(tmp_path):
    config = fimrh.Config.paper().with_values({"planner.horizon": 3})
    sim = fimrh.simulate(config, method="dp", realization=2)
    path = tmp_path / "sim.rrd"
    steps = view.record_simulation(sim, config, save=path)
    assert steps == config.steps
    rows = read(path)
    f32 = np.float32
    truth = rows["/world/sensors/truth"][None]["Points3D:positions"]
    assert np.array_equal(np.array(truth, dtype=f32), sim.truth[:, 2:5].astype(f32))
    estimate = rows["/world/sensors/estimate"]
    assert sorted(estimate) == list(range(config.steps))
    for k in (0, 10, config.steps - 1):
        got = np.array(estimate[k]["Points3D:positions"], dtype=f32)
        assert np.array_equal(got, sim.estimates[k][:, 2:5].astype(f32)), k
        # The ellipsoid is the marginal covariance of the position: R diag(h²) Rᵀ = Σ.
        e = rows["/world/sensors/uncertainty"][k]
        flown = sim.positions[: k + 1].reshape(-1, 3)
        want = marginal_covariance(sim.estimates[k], sim.noise_var, flown, config.prior)
        for j, cov in enumerate(want):
            h = np.array(e["Ellipsoids3D:half_sizes"][j], dtype=np.float64)
            r = rotation(np.array(e["Ellipsoids3D:quaternions"][j], dtype=np.float64))
            np.testing.assert_allclose(r @ np.diag(h**2) @ r.T, cov, rtol=1e-4, atol=1e-6 * np.abs(cov).max())
    plans = rows["/world/agents/0/plan"]
    assert sorted(plans) == list(range(config.steps - 1))
    for k in (0, 5):
        strip = np.array(plans[k]["LineStrips3D:strips"][0])
        assert strip.shape == (4, 3)  # from where it measured, then T = 3 moves
        # The plan's first move is where the agent measured next.
        np.testing.assert_allclose(strip[1], sim.positions[k + 1, 0], rtol=1e-6)
    trace = rows["/cost/trace"]
    assert np.isclose(trace[config.steps - 1]["Scalars:scalars"][0], sim.costs[-1])


def test_a_live_run_is_logged_as_it_goes(tmp_path):
    binary = fimrh_bin()
    cfg = quick_config(tmp_path, steps=25, horizon=2)
    config = fimrh.Config.from_file(cfg)
    out, rid = tmp_path / "run", run_id("rerun")
    path = tmp_path / "live.rrd"
    logged = {}
    watcher = threading.Thread(
        target=lambda: logged.setdefault("steps", view.record_run(rid, save=path, config=config))
    )
    watcher.start()
    time.sleep(0.5)  # the observer's own start (its node, the recording) before the run's
    code, _, err = finish(start_run(binary, cfg, out, rid, "--workers", "1"))
    watcher.join(120)
    assert code == 0, err
    assert logged.get("steps") == 25
    rows = read(path)
    estimate = rows["/world/sensors/estimate"]
    assert sorted(estimate) == list(range(25))
    last = np.loadtxt(out / "estimates.csv", delimiter=",", skiprows=1)
    final = last[last[:, 0] == 24][:, 4:7]
    assert np.array_equal(np.array(estimate[24]["Points3D:positions"], dtype=np.float32),
                          final.astype(np.float32))
    truth = np.loadtxt(out / "truth.csv", delimiter=",", skiprows=1)[:, 3:6]
    assert np.array_equal(np.array(rows["/world/sensors/truth"][None]["Points3D:positions"],
                                   dtype=np.float32), truth.astype(np.float32))
