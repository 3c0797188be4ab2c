"""The parts of a fimrh config (TOML; a run folder's config.toml holds the resolved one) that a
client taking a role needs: steps, agents, sensors, moves and the flight envelope.

A file that cannot be read or parsed, or lacks a key asked for, is a `ConfigError` naming the
file or the key. Values are not checked against their ranges here: `fimrh run` checks the
same config (docs/configuration.md)."""

from __future__ import annotations

import math
import sys
from os import PathLike
from typing import Any, Optional, Union

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python < 3.11: the same parser, from PyPI
    import tomli as tomllib

from .errors import ConfigError

_MISSING = object()


def load(path: Union[str, PathLike[str]]) -> dict[str, Any]:
    """The config at `path` as a dict."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except OSError as e:
        raise ConfigError(f"cannot read the config {path}: {e.strerror or e}") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"the config {path} is not valid TOML: {e}") from None


def get(cfg: dict[str, Any], key: str, default: Any = _MISSING) -> Any:
    """The value of a dotted `key` (`planner.discount`), or `default`; without a default a
    missing key is a `ConfigError`."""
    value: Any = cfg
    for part in key.split("."):
        if not isinstance(value, dict) or part not in value:
            if default is _MISSING:
                raise ConfigError(f"the config has no `{key}`")
            return default
        value = value[part]
    return value


def steps(cfg: dict[str, Any]) -> int:
    return int(get(cfg, "steps"))


def agents(cfg: dict[str, Any]) -> int:
    return len(get(cfg, "agents"))


def sensors(cfg: dict[str, Any]) -> int:
    return int(get(cfg, "world.sensors"))


def move_deltas(cfg: dict[str, Any]) -> list[tuple[float, float, float]]:
    """The 24 moves' displacements, index 3a + v, with the runtime's own arithmetic
    (direction a·45° counter-clockwise from +x, vertical step −climb, 0, +climb)."""
    r = float(get(cfg, "moves.step_length"))
    h = float(get(cfg, "moves.climb"))
    rd = r * math.sqrt(0.5)  # = Rust FRAC_1_SQRT_2 (sqrt is correctly rounded)
    lattice = [(1, 0, 0, 0), (0, 0, 1, 1), (0, 1, 0, 0), (0, 0, -1, 1),
               (-1, 0, 0, 0), (0, 0, -1, -1), (0, -1, 0, 0), (0, 0, 1, -1)]
    out = []
    for a in range(8):
        n, m, p, q = lattice[a]
        for v in range(3):
            out.append((r * n + rd * p, r * m + rd * q, h * (v - 1)))
    return out


Envelope = tuple[float, Optional[float], Optional[list[float]], Optional[list[float]], float]
"""(floor, ceiling, x range, y range, separation) of a flight envelope; None where unbounded."""


def envelope(cfg: dict[str, Any]) -> Envelope:
    """(floor, ceiling, x range, y range, separation) of the flight envelope; None for none."""
    env = cfg.get("envelope", {})
    floor = env.get("floor")
    if floor is None:
        floor = float(get(cfg, "world.z")[1]) + float(env.get("sensor_clearance", 1.0))
    return floor, env.get("ceiling"), env.get("x"), env.get("y"), float(env.get("separation", 0.0))


def inside(position: tuple[float, float, float], env: Envelope) -> bool:
    """True if `position` is inside the envelope (not counting the separation)."""
    floor, ceiling, xr, yr, _ = env
    x, y, z = position
    return (
        z >= floor
        and (ceiling is None or z <= ceiling)
        and (xr is None or xr[0] <= x <= xr[1])
        and (yr is None or yr[0] <= y <= yr[1])
    )
