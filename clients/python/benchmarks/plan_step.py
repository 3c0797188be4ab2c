"""A planning step from Python against the CLI's own timing of the same step.

    FIMRH_BIN=target/release/fimrh python clients/python/benchmarks/plan_step.py [PROBLEM] [N]

Warm, in one process: the median of N calls of `fimrh.plan_problem(text, threads=1)` after
three (the one-thread pool made once and kept), to set beside criterion's
`cargo bench --bench planner -- problem_file_step`: the same parse and plan on a kept
one-thread pool, in Rust.

Cold: each sample a fresh process, alternating `fimrh plan --threads 1 --stats` (the seconds
it reports: plan::plan alone, inside the process) and a Python process timing its first
`fimrh.plan_problem(text, threads=1)` call (parsing, the pool, planning and the answer's
arrays), numpy imported before, as a user's program has it. Both are first calls of a fresh
process, with the same one-time work (the move lattice, the search's thread's buffers).

Default: tests/fixtures/problem-dp-t5.json, N = 21.
"""

import os
import re
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
PY = """
import sys, time, fimrh, numpy  # numpy first: fimrh's arrays import it on first use
text = open(sys.argv[1]).read()
t0 = time.perf_counter()
fimrh.plan_problem(text, threads=1)
print(time.perf_counter() - t0)
"""


def warm(problem: Path, n: int) -> float:
    import time

    import fimrh

    text = problem.read_text()
    times = []
    for i in range(n + 3):
        t0 = time.perf_counter()
        fimrh.plan_problem(text, threads=1)
        if i >= 3:
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    problem = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "tests/fixtures/problem-dp-t5.json"
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 21
    fimrh = os.environ.get("FIMRH_BIN", str(ROOT / "target/release/fimrh"))
    cli, py = [], []
    for _ in range(n):
        err = subprocess.run(
            [fimrh, "plan", "--problem", str(problem), "--threads", "1", "--stats"],
            check=True, capture_output=True, text=True,
        ).stderr
        match = re.search(r": ([0-9.]+) s,", err)
        if match is None:
            raise SystemExit(f"no timing in fimrh plan --stats: {err}")
        cli.append(float(match.group(1)))
        out = subprocess.run(
            [sys.executable, "-c", PY, str(problem)], check=True, capture_output=True, text=True
        ).stdout
        py.append(float(out))
    w = warm(problem, n)
    c, p = statistics.median(cli), statistics.median(py)
    print(f"{problem.name}: fimrh plan {c * 1e3:.3f} ms, fimrh.plan_problem {p * 1e3:.3f} ms "
          f"(first calls of fresh processes, medians of {n}), ratio {p / c:.3f}; warm "
          f"fimrh.plan_problem {w * 1e3:.3f} ms")


if __name__ == "__main__":
    main()
