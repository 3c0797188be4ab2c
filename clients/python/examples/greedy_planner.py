"""Take the planner coordinator's place in a fimrh run: a greedy planner over the 24 moves,
with numpy, that steers the agents from the estimates.

    fimrh run CONFIG --out DIR --run-id demo --planner external &
    python greedy_planner.py --run-id demo --config CONFIG

For every estimate it picks, agent by agent, the move inside the flight envelope whose
measurement lowers tr F⁻¹ the most (A-optimal, one step ahead), adding the chosen agents'
measurements to the information before the next agent plans (sequential coordination). After
the last step's estimate it announces the end of the run, as the coordinator does. Its moves
are those of `fimrh sim CONFIG --method greedy`.

That is all it implements, and it refuses (exit code 2, before it takes the role) a config
that asks for more: `planner.criterion` other than `a_optimal`, `planner.discount` other than
1, `planner.plan_at` other than `estimate`, `planner.belief` other than `point`, with two or
more agents `planner.coordination` other than `sequential`, and `estimator.prior = false` (the information of the first steps is then singular). It plans
greedy whatever `planner.method` says (and so ignores `horizon`, `beam`, `beta`,
`branch_and_bound` and `deadline_ms`, as `greedy` does), and says so when it is not `greedy`.
"""

import argparse
import json
import math
import sys
import time
from typing import Any, Optional

import numpy as np
import numpy.typing as npt

from fimrh.client import ConfigError, Estimate, FimrhError, Move, Role
from fimrh.client import config as fconfig

Vector = npt.NDArray[np.float64]
Settings = tuple[int, int, list[tuple[float, float, float]], fconfig.Envelope]

LN10 = math.log(10.0)


def unsupported(cfg: dict[str, Any]) -> list[str]:
    """What the config asks for that this planner does not do: one line per key."""
    get, show = fconfig.get, json.dumps  # show a value as TOML writes it (false, "joint", 0.9)
    out = []
    criterion = get(cfg, "planner.criterion", "a_optimal")
    if criterion != "a_optimal":
        out.append(
            f"planner.criterion = {show(criterion)}: this planner minimises tr F⁻¹ only "
            "(`a_optimal`)"
        )
    discount = get(cfg, "planner.discount")
    if isinstance(discount, bool) or not isinstance(discount, (int, float)) or discount != 1:
        out.append(
            f"planner.discount = {show(discount)}: this planner gives its planned measurement "
            "weight 1 (`greedy` weighs it by the discount), so it needs discount = 1"
        )
    coordination = get(cfg, "planner.coordination", "sequential")
    agents = fconfig.agents(cfg)
    if agents > 1 and coordination != "sequential":
        out.append(
            f"planner.coordination = {show(coordination)} with {agents} agents: this planner "
            "coordinates `sequential` only (each agent counts the earlier agents' moves)"
        )
    plan_at = get(cfg, "planner.plan_at", "estimate")
    if plan_at != "estimate":
        out.append(
            f"planner.plan_at = {show(plan_at)}: this planner plans at the estimates it is sent "
            "(`estimate`); the truth is the world's"
        )
    belief = get(cfg, "planner.belief", "point")
    if belief != "point":
        out.append(
            f"planner.belief = {show(belief)}: this planner plans at the point estimate "
            "(`point`), not over draws of its uncertainty"
        )
    prior = get(cfg, "estimator.prior", True)
    if prior is not True:
        out.append(
            f"estimator.prior = {show(prior)}: this planner inverts the information, which is "
            "singular without the prior until enough measurements came; it needs prior = true"
        )
    return out


def notes(cfg: dict[str, Any]) -> list[str]:
    """What the config says that this planner does not use, without changing its moves."""
    method = fconfig.get(cfg, "planner.method", "greedy")
    if method == "greedy":
        return []
    return [
        f"planner.method = {json.dumps(method)}: this planner plans greedy (one move ahead) "
        "anyway; its moves are those of `fimrh sim CONFIG --method greedy`"
    ]


def settings(cfg: dict[str, Any]) -> Settings:
    """(steps, agents, moves, envelope) of the config; a `ConfigError` for anything this
    planner cannot do or read."""
    try:
        refused = unsupported(cfg)
        if refused:
            raise ConfigError(
                "the config asks for what this planner does not implement:\n  "
                + "\n  ".join(refused)
            )
        steps, agents = fconfig.steps(cfg), fconfig.agents(cfg)
        return steps, agents, fconfig.move_deltas(cfg), fconfig.envelope(cfg)
    except (TypeError, ValueError, IndexError) as e:
        raise ConfigError(f"a value of the config has the wrong type or shape: {e}") from None


def gradients(x: Vector, params: Vector, noise_var: Vector) -> Vector:
    """h_j = g_j(x)/σ_j for every sensor: g = [−log10 d, 1, γ (x − s)/(d² ln 10)]."""
    s = params[:, 2:5]
    diff = x[None, :] - s
    d2 = np.maximum(np.sum(diff * diff, axis=1), 1e-12)
    d = np.sqrt(d2)
    g = np.empty((len(params), 5))
    g[:, 0] = -np.log10(d)
    g[:, 1] = 1.0
    g[:, 2:5] = params[:, 0:1] * diff / (d2[:, None] * LN10)
    out: Vector = g / np.sqrt(noise_var)[:, None]
    return out


def trace_after(info_inv: Vector, h: Vector) -> float:
    """Σ_j tr((F_j + h_j h_jᵀ)⁻¹) by Sherman–Morrison, from B_j = F_j⁻¹."""
    y = np.einsum("jab,jb->ja", info_inv, h)
    u = np.einsum("ja,ja->j", h, y)
    v = np.einsum("ja,ja->j", y, y)
    return float(np.sum(np.trace(info_inv, axis1=1, axis2=2) - v / (1.0 + u)))


def plan(
    estimate: Estimate, deltas: list[tuple[float, float, float]], env: fconfig.Envelope
) -> list[tuple[int, float]]:
    """One move index per agent, and its cost."""
    n, agents = estimate.sensors, estimate.agents
    params = estimate.view("params")  # numpy views of the message: (n, 5), (n,), (n, 5, 5)
    noise = estimate.view("noise_var")
    info = estimate.view("information")
    separation = env[4]
    chosen: list[tuple[int, float]] = []
    taken: list[tuple[float, float, float]] = []
    for a in range(agents):
        x = estimate.view("positions")[a]
        try:
            inv = np.linalg.inv(info)
        except np.linalg.LinAlgError:
            raise FimrhError(f"step {estimate.step}: the information is singular") from None
        best: Optional[tuple[int, float, tuple[float, float, float]]] = None
        for m, u in enumerate(deltas):
            nxt = (x[0] + u[0], x[1] + u[1], x[2] + u[2])
            if not fconfig.inside(nxt, env):
                continue
            if separation > 0 and any(math.dist(nxt, o) < separation for o in taken):
                continue
            cost = trace_after(inv, gradients(np.array(nxt), params, noise))
            if best is None or cost < best[1]:
                best = (m, cost, nxt)
        if best is None:
            raise FimrhError(f"agent {a} at {tuple(x)} has no move inside the envelope")
        m, cost, nxt = best
        h = gradients(np.array(nxt), params, noise)
        info = info + np.einsum("ja,jb->jab", h, h)
        chosen.append((m, cost))
        taken.append(nxt)
    return chosen


def steer(run_id: str, settings: Settings, timeout: float) -> None:
    steps, agents, deltas, env = settings
    with Role(run_id, "coordinator", timeout=timeout) as planner:
        estimates = planner.subscribe("estimates")
        moves = planner.publisher("moves")
        control = planner.control()
        deadline = time.monotonic() + timeout
        while moves.subscribers() < 1:
            if time.monotonic() > deadline:
                raise FimrhError("the world did not connect in time")
            planner.check_signal()
            time.sleep(0.01)
        step = 0
        while step < steps:
            e = estimates.recv(timeout)
            if e.agents != agents:
                raise FimrhError(
                    f"the run has {e.agents} agents, the config {agents}: give the run's config"
                )
            if e.step != step:
                continue  # a stale or re-sent estimate
            if step + 1 == steps:
                break
            for agent, (m, cost) in enumerate(plan(e, deltas, env)):
                u = deltas[m]
                moves.send(Move(step=step, agent=agent, index=m, u=u, cost=cost,
                                sent_ns=time.clock_gettime_ns(time.CLOCK_MONOTONIC)))
            step += 1
        control.shutdown()


def main() -> int:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--run-id", required=True)
    p.add_argument("--config", required=True, help="the run's config (TOML)")
    p.add_argument("--timeout", type=float, default=60.0)
    a = p.parse_args()
    if not 0 < a.timeout < math.inf:
        p.error(f"--timeout must be a positive number of seconds, got {a.timeout}")
    try:
        cfg = fconfig.load(a.config)
        chosen = settings(cfg)
    except ConfigError as e:
        print(f"greedy_planner: {e}", file=sys.stderr)
        return 2
    for note in notes(cfg):
        print(f"greedy_planner: note: {note}", file=sys.stderr)
    try:
        steer(a.run_id, chosen, a.timeout)
    except FimrhError as e:
        print(f"greedy_planner: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
