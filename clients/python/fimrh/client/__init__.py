"""fimrh.client: watch a fimrh run from Python, or take its world or planner role.

    from fimrh.client import Run
    with Run("demo") as run:
        for e in run.watch("estimates"): print(e.step, e.trace)

The message mirrors (`Measurement`, `Estimate`, `Move`, …) are built from the protocol's one
description, `fimrh protocol layout` (see docs/protocol.md).
"""

from importlib import metadata as _metadata

from .errors import (
    ConfigError,
    FimrhError,
    FlightFileError,
    NoHistory,
    ProtocolMismatch,
    RunTimeout,
    ServiceNotFound,
    Stopped,
)
from .messages import (
    DESCRIPTION,
    LIMITS,
    MESSAGES,
    N_MOVES,
    PROTOCOL_VERSION,
    Estimate,
    Job,
    JobResult,
    Measurement,
    Move,
    Problem,
    WirePlan,
)
from .run import Role, Run

try:
    __version__ = _metadata.version("fimrh")
except _metadata.PackageNotFoundError:  # a source tree that was not installed
    __version__ = "0+unknown"

__all__ = [
    "DESCRIPTION",
    "LIMITS",
    "MESSAGES",
    "N_MOVES",
    "PROTOCOL_VERSION",
    "ConfigError",
    "Estimate",
    "FimrhError",
    "FlightFileError",
    "Job",
    "JobResult",
    "Measurement",
    "Move",
    "NoHistory",
    "Problem",
    "ProtocolMismatch",
    "Role",
    "Run",
    "RunTimeout",
    "ServiceNotFound",
    "Stopped",
    "WirePlan",
    "__version__",
]
