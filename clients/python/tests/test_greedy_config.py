"""The greedy planner example refuses, before it takes the role, every config setting it does
not implement (exit code 2, a message naming the key), and takes the ones it does. No run is
started: a refused config never gets as far as opening a service."""

import subprocess
import sys

import pytest
from conftest import EXAMPLES, ROOT, example, quick_config, team_config

from fimrh.client import config as fconfig

sys.path.insert(0, str(EXAMPLES))
import greedy_planner  # noqa: E402


def planner(cfg):
    """Start greedy_planner.py on `cfg` for a run that does not exist: (exit code, stderr)."""
    proc = example("greedy_planner.py", "--run-id", "py-never-started", "--config", str(cfg),
                   "--timeout", "20")
    try:
        _, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise
    return proc.returncode, err


@pytest.mark.parametrize(
    "changes, says",
    [
        ({"criterion": "d_optimal"}, 'planner.criterion = "d_optimal"'),
        ({"criterion": "e_optimal"}, 'planner.criterion = "e_optimal"'),
        ({"discount": 0.9}, "planner.discount = 0.9"),
        ({"prior": False}, "estimator.prior = false"),
    ],
)
def test_refuses_what_it_does_not_implement(tmp_path, changes, says):
    code, err = planner(quick_config(tmp_path, **changes))
    assert code == 2, err
    assert "does not implement" in err and says in err, err
    assert "Traceback" not in err, err


@pytest.mark.parametrize("coordination", ["independent", "rounds", "joint"])
def test_refuses_a_team_coordination_other_than_sequential(tmp_path, coordination):
    cfg = team_config(tmp_path, coordination, horizon=1)
    code, err = planner(cfg)
    assert code == 2, err
    assert f'planner.coordination = "{coordination}" with 2 agents' in err, err


@pytest.mark.parametrize(
    "line, says",
    [
        ('plan_at = "truth"', 'planner.plan_at = "truth"'),
        ('belief = "samples"', 'planner.belief = "samples"'),
    ],
)
def test_refuses_planning_at_the_truth_or_over_draws(tmp_path, line, says):
    cfg = quick_config(tmp_path)
    text = cfg.read_text()
    assert text.count("[planner]\n") == 1
    cfg.write_text(text.replace("[planner]\n", f"[planner]\n{line}\n"))
    code, err = planner(cfg)
    assert code == 2, err
    assert says in err, err


def test_names_every_refused_key_at_once(tmp_path):
    cfg = team_config(tmp_path, "rounds", criterion="d_optimal", discount=0.5, prior=False)
    code, err = planner(cfg)
    assert code == 2, err
    for key in ("planner.criterion", "planner.discount", "planner.coordination",
                "estimator.prior"):
        assert key in err, (key, err)


def test_refuses_an_unreadable_or_incomplete_config(tmp_path):
    code, err = planner(tmp_path / "missing.toml")
    assert code == 2 and "cannot read the config" in err, err
    bad = tmp_path / "bad.toml"
    bad.write_text("steps = [\n")
    code, err = planner(bad)
    assert code == 2 and "not valid TOML" in err, err
    text = (ROOT / "config" / "quick.toml").read_text()
    no_discount = tmp_path / "no-discount.toml"
    no_discount.write_text(text.replace("discount = 1.0\n", ""))
    code, err = planner(no_discount)
    assert code == 2 and "no `planner.discount`" in err, err
    wrong = quick_config(tmp_path, name="wrong.toml", step_length="ten")
    code, err = planner(wrong)
    assert code == 2 and "wrong type" in err, err
    assert "Traceback" not in err, err


def test_takes_what_it_implements(tmp_path):
    # The defaults of the keys it checks, written out or left out: nothing to refuse.
    assert greedy_planner.unsupported(fconfig.load(ROOT / "config" / "quick.toml")) == []
    text = (ROOT / "config" / "quick.toml").read_text()
    bare = tmp_path / "bare.toml"
    bare.write_text(text.replace('criterion = "a_optimal"\n', "").replace("prior = true\n", ""))
    assert greedy_planner.unsupported(fconfig.load(bare)) == []
    assert greedy_planner.unsupported(fconfig.load(quick_config(tmp_path, discount=1))) == []
    # One agent: every coordination plans it alone, as greedy does.
    for c in ("independent", "sequential", "rounds", "joint"):
        one = quick_config(tmp_path, name=f"{c}.toml")
        one.write_text(one.read_text().replace("[planner]\n", f'[planner]\ncoordination = "{c}"\n'))
        assert greedy_planner.unsupported(fconfig.load(one)) == [], c
    team = team_config(tmp_path, "sequential", name="team.toml")
    assert greedy_planner.unsupported(fconfig.load(team)) == []
    assert greedy_planner.unsupported(fconfig.load(team_config(tmp_path, name="d.toml"))) == []


def test_says_it_plans_greedy_whatever_the_method(tmp_path):
    # quick.toml's method is `dp`: a note, not a refusal (the run's method is `external`).
    notes = greedy_planner.notes(fconfig.load(ROOT / "config" / "quick.toml"))
    assert len(notes) == 1 and 'planner.method = "dp"' in notes[0]
    assert greedy_planner.notes(fconfig.load(quick_config(tmp_path, method="greedy"))) == []
