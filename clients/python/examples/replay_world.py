"""Stand in for the world of a fimrh run: replay a recorded flight (positions and RSS per
sensor) from a CSV, for hardware-in-the-loop and real data.

    fimrh run CONFIG --out DIR --run-id demo --world external &
    python replay_world.py --run-id demo --config CONFIG --flight flight.csv

The flight CSV has the columns time,agent,x,y,z,sensor,rss and optionally noise_var (the format
of `fimrh estimate`); without noise_var give --noise-var. Each time is one step, with one row
per agent and sensor. The replay follows the protocol's lockstep: it sends a step's
measurements, waits for the planner's moves (and ignores them: the recorded flight says where
the agents were), sends the next step, and after the last step waits for the shutdown.
"""

import argparse
import sys
import time
from typing import Any

from fimrh.client import ConfigError, FimrhError, Measurement, Role
from fimrh.client import config as fconfig
from fimrh.client import flight
from fimrh.client.flight import Sample


def monotonic_ns() -> int:
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def replay(
    run_id: str,
    cfg: dict[str, Any],
    steps_in: list[tuple[float, list[Sample]]],
    noise_var: list[float],
    timeout: float,
) -> None:
    steps, agents, sensors = fconfig.steps(cfg), fconfig.agents(cfg), fconfig.sensors(cfg)
    with Role(run_id, "world", timeout=timeout) as world:
        measurements = world.publisher("measurements")
        moves = world.subscribe("moves")
        control = world.control()
        deadline = time.monotonic() + timeout
        while measurements.subscribers() < 1 or moves.publishers() < 1:
            if time.monotonic() > deadline:
                raise FimrhError("the estimator and the planner did not connect in time")
            world.check_signal()
            time.sleep(0.01)
        for k in range(steps):
            t, samples = steps_in[k]
            if [a for a, _, _ in samples] != list(range(agents)):
                raise FimrhError(f"time {t}: the flight must have agents 0..{agents - 1}")
            for agent, pos, rss in samples:
                m = Measurement(step=k, agent=agent, sensors=sensors)
                m.view("position")[:] = pos  # numpy views of the message's arrays
                m.view("rss")[:] = rss  # (sensors,)
                m.view("noise_var")[:] = noise_var
                m.sent_ns = monotonic_ns()
                measurements.send(m)
            if k + 1 == steps:
                break
            got: set[int] = set()
            while len(got) < agents:
                mv = moves.recv(timeout)
                if mv.step == k:
                    got.add(mv.agent)
        control.wait_shutdown(timeout)


def main() -> int:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--run-id", required=True)
    p.add_argument("--config", required=True, help="the run's config (TOML)")
    p.add_argument("--flight", required=True, help="the recorded flight (CSV)")
    p.add_argument("--noise-var", type=float, help="every sensor's noise variance (dB²)")
    p.add_argument("--timeout", type=float, default=60.0)
    a = p.parse_args()
    if not 0 < a.timeout < float("inf"):
        p.error(f"--timeout must be a positive number of seconds, got {a.timeout}")
    try:  # the inputs: a fault here is exit code 2
        cfg = fconfig.load(a.config)
        steps, noise = flight.read(a.flight, fconfig.sensors(cfg))
        if noise is None:
            if a.noise_var is None or not 0 < a.noise_var < float("inf"):
                raise ConfigError("the flight has no noise_var column: give --noise-var (> 0)")
            noise = [a.noise_var] * fconfig.sensors(cfg)
        if len(steps) < fconfig.steps(cfg):
            raise ConfigError(
                f"the flight has {len(steps)} steps, the run needs {fconfig.steps(cfg)}"
            )
    except FimrhError as e:
        print(f"replay_world: {e}", file=sys.stderr)
        return 2
    try:
        replay(a.run_id, cfg, steps, noise, a.timeout)
    except FimrhError as e:
        print(f"replay_world: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
