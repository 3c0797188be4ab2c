"""fimrh in Python.

`fimrh` is the numerical core in process: the configuration, the world, the Fisher information,
the maximum-likelihood estimator, the planners and the closed loop, each the same Rust code the
CLI runs, so every call gives the CLI's numbers bit for bit. Arrays go in as anything numpy reads
as float64 and come out as read-only numpy arrays; a parameter row is (γ, K, s_x, s_y, s_z).

    import fimrh
    config = fimrh.Config.paper().with_values({"planner.method": "greedy"})
    run = fimrh.simulate(config, realization=0)
    print(run.errors[:, 0], run.trace_crlb_at_truth)

`fimrh.client` is the runtime's client: watch a live `fimrh run`, or take its world or planner
role over iceoryx2 (see `fimrh.client`'s docstring).
"""

from ._core import (
    MAX_HORIZON,
    METHODS,
    N_MOVES,
    Config,
    Estimate,
    Estimator,
    InvalidInput,
    Plan,
    PlanFailed,
    Simulation,
    World,
    __version__,
    cost,
    crlb_sd,
    fisher_information,
    mean_rss,
    plan,
    plan_problem,
    simulate,
)

__all__ = [
    "MAX_HORIZON",
    "METHODS",
    "N_MOVES",
    "Config",
    "Estimate",
    "Estimator",
    "InvalidInput",
    "Plan",
    "PlanFailed",
    "Simulation",
    "World",
    "__version__",
    "cost",
    "crlb_sd",
    "fisher_information",
    "mean_rss",
    "plan",
    "plan_problem",
    "simulate",
]
