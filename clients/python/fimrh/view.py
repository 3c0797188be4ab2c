"""Rerun views of fimrh runs: the agents and their flown and planned paths, the sensors' true and
estimated positions, each estimate's uncertainty as an ellipsoid, and tr F⁻¹ over the steps.
It needs the optional extra: `pip install "./clients/python[rerun]"` (rerun-sdk).

    python -m fimrh.view --run-id demo --save demo.rrd    # a live run; start it first
    python -m fimrh.view --simulate --save sim.rrd        # the paper's config, in process
    rerun demo.rrd                                         # look at it (or --spawn)

A live run's messages carry no plans, only the moves flown; a simulation in process has the
plans too. The true sensors of a live run are drawn from its config's seed (`--config`), as its
world does, so leave them out for a run whose world is external.

Entities, by step (timeline `step`): `world/sensors/truth` (static), `world/sensors/estimate`,
`world/sensors/uncertainty` (1-σ ellipsoids of the position's marginal covariance, the
position block of F⁻¹), `world/agents/{a}` with `/path` (flown) and `/plan` (planned), and
`cost/trace` (tr F⁻¹ at the estimate). Coordinates are the run's, in metres.
"""

from __future__ import annotations

import argparse
import sys
from os import PathLike
from typing import Any, Optional, Union

import numpy as np
import numpy.typing as npt

import fimrh

Array = npt.NDArray[np.float64]


def _rerun() -> Any:
    try:
        import rerun
    except ModuleNotFoundError:
        raise ModuleNotFoundError(
            'fimrh.view needs rerun-sdk: pip install "./clients/python[rerun]"'
        ) from None
    return rerun


def ellipsoids(information: npt.ArrayLike, sigmas: float = 1.0) -> tuple[Array, Array]:
    """The uncertainty ellipsoid of every sensor's position from its information (n, 5, 5):
    the half sizes (n, 3) and rotations as quaternions (n, 4, x y z w) of `sigmas` standard
    deviations of the position's marginal covariance (rows 2..5 of F⁻¹); a singular F gives
    infinite half sizes."""
    f = np.asarray(information, dtype=np.float64)
    half = np.full((len(f), 3), np.inf)
    quats = np.tile([0.0, 0.0, 0.0, 1.0], (len(f), 1))
    for j, block in enumerate(f):
        try:
            cov = np.linalg.inv(block)[2:5, 2:5]
        except np.linalg.LinAlgError:
            continue
        values, vectors = np.linalg.eigh((cov + cov.T) / 2)
        if np.linalg.det(vectors) < 0:
            vectors[:, 0] = -vectors[:, 0]
        half[j] = sigmas * np.sqrt(np.maximum(values, 0.0))
        quats[j] = _quaternion(vectors)
    return half, quats


def _quaternion(r: Array) -> Array:
    """The unit quaternion (x, y, z, w) of the rotation matrix `r`."""
    t = np.trace(r)
    if t > 0:
        s = 2.0 * np.sqrt(1.0 + t)
        q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, s / 4]
    else:
        i = int(np.argmax(np.diagonal(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        q = [0.0, 0.0, 0.0, (r[k, j] - r[j, k]) / s]
        q[i] = s / 4
        q[j] = (r[j, i] + r[i, j]) / s
        q[k] = (r[k, i] + r[i, k]) / s
    out: Array = np.array(q) / np.linalg.norm(q)
    return out


class Recorder:
    """Logs a run step by step into a Rerun recording: saved to `save` (an .rrd file), or shown
    in a viewer it spawns (`spawn=True`)."""

    def __init__(
        self,
        name: str,
        *,
        save: Optional[Union[str, PathLike[str]]] = None,
        spawn: bool = False,
    ) -> None:
        rr = _rerun()
        if (save is None) == (not spawn):
            raise ValueError("give one of save (an .rrd path) or spawn=True")
        self._rr = rr
        self.recording = rr.RecordingStream("fimrh", recording_id=name)
        if save is not None:
            self.recording.save(str(save))
        else:
            self.recording.spawn()
        self._paths: dict[int, list[Array]] = {}
        self.steps = 0

    def truth(self, truth: npt.ArrayLike) -> None:
        """The true sensors, (n, 5): static."""
        t = np.asarray(truth, dtype=np.float64)
        self.recording.log(
            "world/sensors/truth", self._rr.Points3D(t[:, 2:5], colors=[0, 160, 0], radii=1.5),
            static=True,
        )

    def step(
        self,
        step: int,
        agents: npt.ArrayLike,
        params: npt.ArrayLike,
        information: npt.ArrayLike,
        trace: float,
        plans: Optional[npt.ArrayLike] = None,
    ) -> None:
        """One step: where the agents measured (agents, 3), the estimate (n, 5) and its
        information (n, 5, 5), tr F⁻¹ at it, and the plans made there (agents, T + 1, 3)."""
        rr, rec = self._rr, self.recording
        rec.set_time("step", sequence=step)
        x = np.asarray(agents, dtype=np.float64)
        p = np.asarray(params, dtype=np.float64)
        centers = p[:, 2:5]
        half, quats = ellipsoids(information)
        rec.log("world/sensors/estimate", rr.Points3D(centers, colors=[220, 40, 40], radii=1.0))
        rec.log(
            "world/sensors/uncertainty",
            rr.Ellipsoids3D(
                centers=centers,
                half_sizes=np.where(np.isfinite(half), half, 0.0),
                quaternions=[rr.Quaternion(xyzw=q) for q in quats],
                colors=[220, 40, 40, 80],
            ),
        )
        for a, xa in enumerate(x):
            path = self._paths.setdefault(a, [])
            path.append(xa)
            rec.log(f"world/agents/{a}", rr.Points3D([xa], colors=[40, 90, 220], radii=2.0))
            rec.log(f"world/agents/{a}/path", rr.LineStrips3D([np.array(path)]))
        if plans is not None:
            for a, plan in enumerate(np.asarray(plans, dtype=np.float64)):
                rec.log(f"world/agents/{a}/plan", rr.LineStrips3D([plan], colors=[240, 160, 0]))
        rec.log("cost/trace", rr.Scalars(trace))
        self.steps += 1

    def close(self) -> None:
        """Write out what is buffered."""
        self.recording.flush()


def record_simulation(
    sim: fimrh.Simulation,
    config: fimrh.Config,
    *,
    save: Optional[Union[str, PathLike[str]]] = None,
    spawn: bool = False,
    name: str = "simulation",
) -> int:
    """Log a simulation made in process (`fimrh.simulate(config, …)`), plans included; the
    uncertainty at each step is the information of the measurements so far at that step's
    estimate (the prior added where the config has it). Returns the steps logged."""
    r = Recorder(name, save=save, spawn=spawn)
    r.truth(sim.truth)
    prior = config.prior if config.get("estimator.prior") else None
    positions = sim.positions
    for k in range(len(sim.estimates)):
        flown = positions[: k + 1].reshape(-1, 3)
        info = fimrh.fisher_information(sim.estimates[k], sim.noise_var, flown, prior=prior)
        plans = sim.plans[k] if k < len(sim.plans) else None
        r.step(k, positions[k], sim.estimates[k], info, float(sim.costs[k]), plans)
    r.close()
    return r.steps


def record_run(
    run_id: str,
    *,
    save: Optional[Union[str, PathLike[str]]] = None,
    spawn: bool = False,
    config: Optional[fimrh.Config] = None,
    realization: int = 0,
    timeout: float = 60.0,
) -> int:
    """Watch a live run's estimates and log every one until the run ends; start it before the
    run (it waits for the run's services). With `config`, the true sensors are drawn from its
    seed as the run's world does. Returns the steps logged."""
    from fimrh.client import Run

    r = Recorder(run_id, save=save, spawn=spawn)
    if config is not None:
        r.truth(fimrh.World(config, realization).truth)
    try:
        with Run(run_id, timeout=timeout) as run:
            for e in run.watch("estimates"):
                r.step(
                    e.step, e.view("positions"), e.view("params"), e.view("information"), e.trace
                )
    finally:
        r.close()
    return r.steps


def main() -> int:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--run-id", help="a live run to watch (start this first)")
    what.add_argument("--simulate", action="store_true", help="simulate the config in process")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--save", help="write the recording to this .rrd file")
    where.add_argument("--spawn", action="store_true", help="show it in a Rerun viewer")
    p.add_argument("--config", help="the run's config (TOML); default: the paper's")
    p.add_argument("--realization", type=int, default=0)
    p.add_argument("--method", help="with --simulate: override planner.method")
    p.add_argument("--timeout", type=float, default=60.0)
    a = p.parse_args()
    from fimrh.client import FimrhError

    try:
        config = fimrh.Config.from_file(a.config) if a.config else None
        if a.simulate:
            config = config or fimrh.Config.paper()
            sim = fimrh.simulate(config, realization=a.realization, method=a.method)
            steps = record_simulation(sim, config, save=a.save, spawn=a.spawn)
        else:
            steps = record_run(
                a.run_id, save=a.save, spawn=a.spawn, config=config,
                realization=a.realization, timeout=a.timeout,
            )
    except ValueError as e:  # fimrh.InvalidInput among them: the inputs
        print(f"fimrh.view: {e}", file=sys.stderr)
        return 2
    except (FimrhError, fimrh.PlanFailed) as e:  # no run, a timeout, a signal
        print(f"fimrh.view: {e}", file=sys.stderr)
        return 1
    print(f"fimrh.view: {steps} steps logged", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
