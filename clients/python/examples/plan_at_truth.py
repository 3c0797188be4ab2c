"""Does lookahead pay when the planner knows the truth? dp (T = 5) against greedy, both planning
at the true parameters, on the same realizations of the paper's world, in process; prints the
paired comparison.

    python plan_at_truth.py [REALIZATIONS]     (default 30)
"""

import math
import sys

import numpy as np
import numpy.typing as npt

import fimrh


def sign_test(wins: int, n: int) -> float:
    """Two-sided exact sign test: the chance of a split at least this uneven under no effect."""
    tail = sum(math.comb(n, k) for k in range(min(wins, n - wins) + 1)) / 2**n
    return min(1.0, 2.0 * tail)


def main() -> None:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 30
    paper = fimrh.Config.paper()
    arms = {
        method: paper.with_values({"planner.method": method, "planner.plan_at": "truth"})
        for method in ("dp", "greedy")
    }
    crlb: dict[str, npt.NDArray[np.float64]] = {}
    error: dict[str, npt.NDArray[np.float64]] = {}
    for name, config in arms.items():
        runs = [fimrh.simulate(config, realization=r) for r in range(n)]
        crlb[name] = np.array([run.trace_crlb_at_truth for run in runs])
        error[name] = np.array([np.median(run.errors[:, 0]) for run in runs])
    a, b = arms
    wins = int((crlb[a] < crlb[b]).sum())
    for name in arms:
        print(f"{name:>6}: median tr F⁻¹ at the truth {np.median(crlb[name]):9.1f}, "
              f"median location error {np.median(error[name]):5.1f} m")
    print(f"{a} ends lower on {wins} of {n} realizations (sign test p = {sign_test(wins, n):.2g})")


if __name__ == "__main__":
    main()
