"""Recorded flights: the CSV that `fimrh estimate` reads and `replay_world.py` replays
(columns time,agent,x,y,z,sensor,rss and optionally noise_var; docs/usage.md#estimate), and
its conversion from a run's measurement log (measurements.csv)."""

from __future__ import annotations

import csv
import math
from os import PathLike
from typing import Optional, Union

Path = Union[str, PathLike[str]]
Sample = tuple[int, tuple[float, ...], list[float]]
"""One agent's measurement at one time: (agent, (x, y, z), RSS of every sensor)."""

from .errors import FlightFileError

COLUMNS = ("time", "agent", "x", "y", "z", "sensor", "rss")


def read(
    path: Path, sensors: int
) -> tuple[list[tuple[float, list[Sample]]], Optional[list[float]]]:
    """The steps of the flight in `path`: a list of (time, [(agent, (x, y, z), [rss per sensor])]
    in agent order]) and the noise variance per sensor (None without the column)."""
    steps: list[tuple[float, list[Sample]]] = []
    noise: list[Optional[float]] = [None] * sensors
    try:
        f = open(path, newline="", encoding="utf-8")
    except OSError as e:
        raise FlightFileError(f"cannot read the flight {path}: {e.strerror or e}") from None
    with f:
        rows = (r for r in csv.reader(f) if r and not r[0].lstrip().startswith("#"))
        header = [h.strip() for h in next(rows, [])]
        missing = [c for c in COLUMNS if c not in header]
        if missing:
            raise FlightFileError(f"{path}: the header has no {', '.join(missing)} column")
        col = {c: header.index(c) for c in header}
        current: dict[int, tuple[tuple[float, ...], list[Optional[float]]]] = {}
        time: Optional[float] = None
        for line, row in enumerate(rows, start=2):
            try:
                t = float(row[col["time"]])
                agent, sensor = int(row[col["agent"]]), int(row[col["sensor"]])
                pos = tuple(float(row[col[c]]) for c in "xyz")
                rss = float(row[col["rss"]])
                nv = float(row[col["noise_var"]]) if "noise_var" in col else None
            except (ValueError, IndexError) as e:
                raise FlightFileError(f"{path} line {line}: {e}") from None
            if not all(math.isfinite(v) for v in (t, rss, *pos)):
                raise FlightFileError(f"{path} line {line}: a value is not finite")
            if not 0 <= sensor < sensors:
                raise FlightFileError(f"{path} line {line}: unknown sensor {sensor}")
            if time is not None and t < time:
                raise FlightFileError(f"{path} line {line}: steps out of order")
            if t != time:
                if current and time is not None:
                    steps.append((time, _close(path, current, sensors)))
                current, time = {}, t
            _, values = current.setdefault(agent, (pos, [None] * sensors))
            values[sensor] = rss
            if nv is not None:
                noise[sensor] = nv
        if current and time is not None:
            steps.append((time, _close(path, current, sensors)))
    known = [v for v in noise if v is not None]
    return steps, (known if len(known) == sensors else None)


def _close(
    path: Path,
    current: dict[int, tuple[tuple[float, ...], list[Optional[float]]]],
    sensors: int,
) -> list[Sample]:
    out: list[Sample] = []
    for agent in sorted(current):
        pos, values = current[agent]
        full = [v for v in values if v is not None]
        if len(full) != sensors:
            raise FlightFileError(f"{path}: agent {agent} lacks a sensor's row at one time")
        out.append((agent, pos, full))
    return out


def from_measurement_log(log_path: Path, out_path: Path) -> int:
    """Write the recorded flight of a run's measurement log (measurements.csv: a first line
    naming the run, then step,agent,x,y,z,rss_0..,noise_var_0..) as a flight CSV, with the
    step as the time. Numbers are copied as written, so they stay bit for bit."""
    with open(log_path, encoding="utf-8") as f, open(out_path, "w", encoding="utf-8") as out:
        lines = [l.rstrip("\n") for l in f if not l.startswith("#")]
        header = lines[0].split(",")
        sensors = sum(1 for h in header if h.startswith("rss_"))
        out.write("time,agent,x,y,z,sensor,rss,noise_var\n")
        for line in lines[1:]:
            v = line.split(",")
            for j in range(sensors):
                out.write(",".join([*v[:5], str(j), v[5 + j], v[5 + sensors + j]]) + "\n")
    return sensors
