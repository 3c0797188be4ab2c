"""The parts of a fimrh config (TOML; a run folder's config.toml holds the resolved one) that a
client taking a role needs: steps, agents, sensors, moves and the flight envelope."""

import math
import tomllib


def load(path):
    """The config at `path` as a dict."""
    with open(path, "rb") as f:
        return tomllib.load(f)


def steps(cfg):
    return int(cfg["steps"])


def agents(cfg):
    return len(cfg["agents"])


def sensors(cfg):
    return int(cfg["world"]["sensors"])


def move_deltas(cfg):
    """The 24 moves' displacements, index 3a + v, with the runtime's own arithmetic
    (direction a·45° counter-clockwise from +x, vertical step −climb, 0, +climb)."""
    r = float(cfg["moves"]["step_length"])
    h = float(cfg["moves"]["climb"])
    rd = r * math.sqrt(0.5)  # = Rust FRAC_1_SQRT_2 (sqrt is correctly rounded)
    lattice = [(1, 0, 0, 0), (0, 0, 1, 1), (0, 1, 0, 0), (0, 0, -1, 1),
               (-1, 0, 0, 0), (0, 0, -1, -1), (0, -1, 0, 0), (0, 0, 1, -1)]
    out = []
    for a in range(8):
        n, m, p, q = lattice[a]
        for v in range(3):
            out.append((r * n + rd * p, r * m + rd * q, h * (v - 1)))
    return out


def envelope(cfg):
    """(floor, ceiling, x range, y range, separation) of the flight envelope; None for none."""
    env = cfg.get("envelope", {})
    floor = env.get("floor")
    if floor is None:
        floor = float(cfg["world"]["z"][1]) + float(env.get("sensor_clearance", 1.0))
    return floor, env.get("ceiling"), env.get("x"), env.get("y"), float(env.get("separation", 0.0))


def inside(position, env):
    """True if `position` is inside the envelope (not counting the separation)."""
    floor, ceiling, xr, yr, _ = env
    x, y, z = position
    return (
        z >= floor
        and (ceiling is None or z <= ceiling)
        and (xr is None or xr[0] <= x <= xr[1])
        and (yr is None or yr[0] <= y <= yr[1])
    )
