"""The in-process core (`fimrh`, the Rust extension) against the CLI, bit for bit, and against
independent references: a numpy Fisher information, finite differences of the model."""

import csv
import json
import subprocess
import threading
import time

import numpy as np
import pytest

import fimrh
from fimrh.client import flight

from conftest import ROOT, fimrh_bin

FIXTURES = ROOT / "tests" / "fixtures"


def read_csv(path):
    with open(path, newline="") as f:
        rows = [r for r in csv.reader(f) if r and not r[0].startswith("#")]
    return rows[0], rows[1:]


def table(path, columns):
    """The named columns of a run folder's CSV as a float array (the CLI writes every f64 in its
    shortest round-trip form, so float() gives back its bits)."""
    head, rows = read_csv(path)
    at = [head.index(c) for c in columns]
    return np.array([[float(r[i]) for i in at] for r in rows])


@pytest.fixture(scope="module")
def sim_dp(tmp_path_factory):
    """`fimrh sim` of the embedded paper config, dp T = 5, realization 1, and the same run in
    process."""
    out = tmp_path_factory.mktemp("sim")
    subprocess.run(
        [fimrh_bin(), "sim", "--method", "dp", "--realization", "1", "--out", str(out)],
        check=True,
        capture_output=True,
    )
    run = fimrh.simulate(fimrh.Config.paper(), method="dp", realization=1)
    return out, run


def test_simulate_is_fimrh_sim_bit_for_bit(sim_dp):
    out, run = sim_dp
    config = fimrh.Config.paper()
    steps, n = config.steps, config.sensors
    assert run.positions.shape == (steps, 1, 3)
    assert np.array_equal(run.positions[:, 0, :], table(out / "trajectory.csv", "xyz"))
    estimates = table(out / "estimates.csv", ["gamma", "k", "x", "y", "z"])
    assert np.array_equal(run.estimates.reshape(steps * n, 5), estimates)
    rss = table(out / "measurements.csv", [f"rss_{j}" for j in range(n)])
    assert np.array_equal(run.rss[:, 0, :], rss)
    truth = table(out / "truth.csv", ["gamma", "k", "x", "y", "z"])
    assert np.array_equal(run.truth, truth)
    summary = json.loads((out / "summary.json").read_text())
    assert run.trace_crlb_at_truth == summary["trace_crlb_at_truth"]
    assert run.trace_crlb_at_estimate == summary["trace_crlb_at_estimate"]
    assert run.trace_crlb_at_truth_without_prior == summary["trace_crlb_at_truth_without_prior"]
    assert list(run.errors[:, 0]) == summary["loc_error"]
    assert run.leaves == summary["search"]["leaves_evaluated"]
    # Every plan starts where the agent measured, and the agent then flew its first move.
    assert len(run.plans) == steps - 1
    for k, plan in enumerate(run.plans):
        assert plan.shape == (1, 6, 3), (k, plan.shape)  # T = 5 moves from where it measured
        assert np.array_equal(plan[:, 0], run.positions[k]) and np.array_equal(
            plan[:, 1], run.positions[k + 1]
        )


def test_information_of_the_flight_is_the_summarys_crlb(sim_dp):
    """The information of the sim's flight at the truth, from the prior, costs what summary.json
    says (the same sum in the same order: the same bits)."""
    out, run = sim_dp
    config = fimrh.Config.paper()
    info = fimrh.fisher_information(
        run.truth, run.noise_var, run.positions.reshape(-1, 3), prior=config.prior
    )
    summary = json.loads((out / "summary.json").read_text())
    assert fimrh.cost(info) == summary["trace_crlb_at_truth"]
    alone = fimrh.fisher_information(run.truth, run.noise_var, run.positions.reshape(-1, 3))
    assert fimrh.cost(alone) == summary["trace_crlb_at_truth_without_prior"]


def numpy_information(params, noise_var, positions):
    """Σ g gᵀ / σ² with g = ∂μ/∂θ of μ = K − γ log10 ‖x − s‖, written here from the model."""
    out = np.zeros((len(params), 5, 5))
    for j, (gamma, _k, *s) in enumerate(params):
        diff = positions - np.array(s)
        d2 = (diff**2).sum(axis=1)
        g = np.column_stack(
            [-0.5 * np.log10(d2), np.ones(len(d2)), gamma * diff / (d2[:, None] * np.log(10))]
        )
        out[j] = g.T @ g / noise_var[j]
    return out


def test_information_matches_numpy_and_finite_differences():
    rng = np.random.default_rng(3)
    params = np.column_stack(
        [rng.uniform(2, 5, 4), rng.uniform(-40, -20, 4), rng.uniform(-100, 100, (4, 2)),
         np.zeros(4)]
    )
    noise = rng.uniform(0.5, 5, 4)
    positions = rng.uniform(-150, 150, (40, 3)) + [0, 0, 60]
    info = fimrh.fisher_information(params, noise, positions)
    want = numpy_information(params, noise, positions)
    np.testing.assert_allclose(info, want, rtol=1e-12, atol=1e-14)
    # The gradient inside it, by central differences of the model's mean RSS.
    x = positions[:1]
    h = 1e-6
    for j in range(4):
        g = np.empty(5)
        for i in range(5):
            up, down = params.copy(), params.copy()
            up[j, i] += h
            down[j, i] -= h
            g[i] = (fimrh.mean_rss(up, x)[0, j] - fimrh.mean_rss(down, x)[0, j]) / (2 * h)
        one = fimrh.fisher_information(params[j : j + 1], noise[j : j + 1], x)[0]
        np.testing.assert_allclose(one, np.outer(g, g) / noise[j], rtol=1e-6, atol=1e-7)
    # The CRLB sd is √diag(F⁻¹).
    sd = fimrh.crlb_sd(info)
    np.testing.assert_allclose(
        sd, np.sqrt(np.diagonal(np.linalg.inv(want), axis1=1, axis2=2)), rtol=1e-8
    )
    np.testing.assert_allclose(
        fimrh.cost(info), np.trace(np.linalg.inv(want), axis1=1, axis2=2).sum(), rtol=1e-8
    )


def test_the_estimator_is_fimrh_estimate_bit_for_bit(sim_dp, tmp_path):
    """The sim's measurements fed to fimrh.Estimator step by step give the sim's estimates, and
    `fimrh estimate` on the same flight gives them too, with the same CRLB sd."""
    out, run = sim_dp
    config = fimrh.Config.paper()
    estimator = fimrh.Estimator(config, run.noise_var)
    for k in range(config.steps):
        e = estimator.step(run.positions[k], run.rss[k])
        assert np.array_equal(e.params, run.estimates[k])
        assert e.cost == run.costs[k]
    flight_csv = tmp_path / "flight.csv"
    flight.from_measurement_log(out / "measurements.csv", flight_csv)
    fit = tmp_path / "fit"
    subprocess.run(
        [fimrh_bin(), "estimate", "--measurements", str(flight_csv), "--out", str(fit)],
        check=True,
        capture_output=True,
    )
    final = table(fit / "final.csv", ["gamma", "k", "x", "y", "z"])
    assert np.array_equal(e.params, final)
    sd = table(fit / "final.csv", ["sd_gamma", "sd_k", "sd_x", "sd_y", "sd_z"])
    assert np.array_equal(e.sd, sd)
    assert np.array_equal(e.sd, fimrh.crlb_sd(e.information))


@pytest.mark.parametrize("name", ["problem-dp-t3.json", "problem-dp-t4.json"])
def test_a_plan_is_fimrh_plan_bit_for_bit(name):
    path = FIXTURES / name
    cli = json.loads(
        subprocess.run(
            [fimrh_bin(), "plan", "--problem", str(path)], check=True, capture_output=True, text=True
        ).stdout
    )
    plan = fimrh.plan_problem(path.read_text())
    assert plan.cost == cli["cost"]
    assert plan.displacements.tolist() == cli["moves"]
    assert plan.gap is None and plan.leaves > 0


def test_plan_from_arrays_is_the_problem_files_plan():
    """fimrh.plan on the config's planner, from arrays, plans what the same problem as a file
    does (the config's settings written into the file)."""
    problem = json.loads((FIXTURES / "problem-dp-t3.json").read_text())
    s = problem["planner"]
    config = fimrh.Config.paper().with_values(
        {
            "planner.method": s["method"],
            "planner.horizon": s["horizon"],
            "moves.step_length": s["step_length"],
            "moves.climb": s["climb"],
        }
    )
    assert config.get("planner.discount") == s.get("discount", 1.0)
    params = [[x["gamma"], x["k"], *x["position"]] for x in problem["sensors"]]
    noise = [x["noise_var"] for x in problem["sensors"]]
    info = [x["information"] for x in problem["sensors"]]
    no_envelope = config.with_values({"envelope.floor": -1e6, "envelope.ceiling": 1e6})
    mine = fimrh.plan(
        no_envelope, problem["position"], params, noise, info, step=problem["step"]
    )
    theirs = fimrh.plan_problem(json.dumps(problem))
    assert (mine.moves, mine.cost) == (theirs.moves, theirs.cost)
    # The same step planned at other parameters is another problem: the answer follows them.
    greedy = fimrh.plan(no_envelope, problem["position"], params, noise, info, method="greedy")
    assert len(greedy.moves) == 1


def test_errors_carry_the_clis_messages(tmp_path):
    for path in sorted((FIXTURES / "invalid-problems").glob("*.json")):
        want = path.with_suffix(".expect").read_text().strip()
        with pytest.raises(fimrh.InvalidInput) as e:
            fimrh.plan_problem(path.read_text())
        assert want in str(e.value), path.name
    bad = tmp_path / "bad.toml"
    bad.write_text((ROOT / "config" / "paper.toml").read_text().replace("horizon = 5", "horizon = 0"))
    cli = subprocess.run(
        [fimrh_bin(), "sim", str(bad), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
    )
    assert cli.returncode == 2
    with pytest.raises(fimrh.InvalidInput) as e:
        fimrh.Config.from_file(bad)
    assert str(e.value) in cli.stderr


def test_inputs_are_checked():
    config = fimrh.Config.paper()
    with pytest.raises(fimrh.InvalidInput, match=r"params: must have shape \(n, 5\)"):
        fimrh.fisher_information(np.zeros((3, 4)), [1, 1, 1], [[0, 0, 50]])
    with pytest.raises(fimrh.InvalidInput, match="finite"):
        fimrh.mean_rss([[3, -30, 0, 0, np.nan]], [[0, 0, 50]])
    with pytest.raises(fimrh.InvalidInput, match="noise_var"):
        fimrh.Estimator(config, [1.0] * 4)
    with pytest.raises(fimrh.InvalidInput, match="realization 50 is out of range"):
        fimrh.World(config, 50)
    with pytest.raises(fimrh.InvalidInput, match="unknown method `nope`"):
        fimrh.simulate(config, method="nope")
    with pytest.raises(fimrh.InvalidInput, match="move index must be in 0..24"):
        fimrh.World(config).apply([24])
    with pytest.raises(fimrh.InvalidInput, match="no key `planner.nope`"):
        config.get("planner.nope")
    with pytest.raises(fimrh.InvalidInput, match="planner.horizon"):
        config.with_values({"planner.horizon": 0})
    with pytest.raises(fimrh.InvalidInput, match=r"threads: must be in 1..=1024, got 0"):
        fimrh.simulate(config, threads=0)


def test_the_world_measures_as_the_sim_does(sim_dp):
    _, run = sim_dp
    world = fimrh.World(fimrh.Config.paper(), 1)
    assert np.array_equal(world.truth, run.truth)
    assert np.array_equal(world.agents, run.positions[0])
    assert np.array_equal(world.measure(0), run.rss[0, 0])


def test_results_are_read_only_and_print(sim_dp):
    _, run = sim_dp
    with pytest.raises(ValueError):
        run.estimates[0, 0, 0] = 1.0
    assert "Simulation(method=\"dp\"" in repr(run)
    assert repr(fimrh.Config.paper()).startswith("Config(method=\"dp\", horizon=5")
    assert fimrh.Config.paper() == fimrh.Config.from_toml(fimrh.Config.paper().to_toml())


def test_long_calls_release_the_gil():
    """While a simulation runs in one thread, another thread runs Python: it wakes from its
    sleeps inside the call's span (with the GIL held it could not until the call returned)."""
    config = fimrh.Config.paper().with_values({"planner.horizon": 4})
    started = threading.Event()
    span = {}

    def work():
        started.set()
        t0 = time.monotonic()
        fimrh.simulate(config, method="dp", threads=1)
        span["call"] = (t0, time.monotonic())

    t = threading.Thread(target=work)
    t.start()
    started.wait()
    woke = []
    while t.is_alive():
        time.sleep(0.005)
        woke.append(time.monotonic())
    t.join()
    t0, t1 = span["call"]
    assert sum(t0 < w < t1 for w in woke) > 0, (t1 - t0, woke[:3])


def test_the_readmes_examples_run():
    """The in-process snippets of the README and of this package's README, as written."""
    import re

    for readme in (ROOT / "README.md", ROOT / "clients" / "python" / "README.md"):
        blocks = re.findall(r"```python\n(.*?)```", readme.read_text(), flags=re.S)
        core = [b for b in blocks if b.startswith("import fimrh\n")]
        assert core, readme
        for block in core:
            scope: dict = {}
            exec(compile(block, str(readme), "exec"), scope)
            assert isinstance(scope["step"], fimrh.Plan) and len(scope["step"].moves) == 3
            assert isinstance(scope["run"], fimrh.Simulation)
