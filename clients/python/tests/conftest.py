"""Fixtures: the fimrh binary (FIMRH_BIN, or the workspace's target/release/fimrh) and helpers
that start real `fimrh run` processes."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def fimrh_bin():
    path = Path(os.environ.get("FIMRH_BIN", ROOT / "target" / "release" / "fimrh"))
    if not path.exists():
        message = f"no fimrh binary at {path}: build it (cargo build --release) or set FIMRH_BIN"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    return str(path)


@pytest.fixture
def fimrh():
    return fimrh_bin()


def quick_config(tmp_path, name="config.toml", **changes):
    """config/quick.toml with top-level or section keys replaced (`steps=…`, `horizon=…`)."""
    text = (ROOT / "config" / "quick.toml").read_text()
    for key, value in changes.items():
        if isinstance(value, bool):
            value = "true" if value else "false"
        else:
            value = f'"{value}"' if isinstance(value, str) else str(value)
        text, n = re.subn(rf"(?m)^{key} = .*$", f"{key} = {value}", text, count=1)
        assert n == 1, key
    path = tmp_path / name
    path.write_text(text)
    return path


def team_config(tmp_path, coordination=None, name="config.toml", extra="", **changes):
    """quick_config with a second agent (at the opposite corner), `planner.coordination` set
    (or left to its default) and `extra` TOML appended (e.g. an `[envelope]` table)."""
    path = quick_config(tmp_path, name=name, **changes)
    text = path.read_text()
    first = "start = [100.0, -100.0, 50.0]\n"
    assert text.count(first) == 1
    text = text.replace(first, first + "\n[[agents]]\nstart = [-100.0, 100.0, 50.0]\n")
    if coordination is not None:
        text, n = re.subn(r"(?m)^(\[planner\]\n)", rf'\1coordination = "{coordination}"\n', text)
        assert n == 1
    path.write_text(text + extra)
    return path


def start_run(fimrh, config, out, run_id, *args):
    """`fimrh run CONFIG --out OUT --run-id RUN_ID ARGS…` in the background."""
    return subprocess.Popen(
        [fimrh, "run", str(config), "--out", str(out), "--run-id", run_id, "--timeout-s", "60",
         *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def finish(proc, timeout=300):
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def example(name, *args):
    """Start an example script with this interpreter."""
    return subprocess.Popen(
        [sys.executable, str(EXAMPLES / name), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def run_id(tag):
    return f"py-{tag}-{os.getpid()}"
