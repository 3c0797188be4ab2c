"""Types of the message mirrors (messages.py). Written by tools/message_stubs.py from
protocol.json: do not edit."""

import ctypes
from typing import Any, TypeVar

import numpy.typing as npt

_M = TypeVar("_M", bound=ctypes.Structure)

DESCRIPTION: dict[str, Any]
PROTOCOL_VERSION: int
LIMITS: dict[str, int]
N_MOVES: int


class Measurement(ctypes.Structure):
    """Mirror of the Rust `Measurement` (iceoryx2 type `fimrh::Measurement`)."""

    step: int
    agent: int
    sensors: int
    position: ctypes.Array[Any]
    rss: ctypes.Array[Any]
    noise_var: ctypes.Array[Any]
    sent_ns: int
    def __init__(self, *, step: int = ..., agent: int = ..., sensors: int = ..., position: Any = ..., rss: Any = ..., noise_var: Any = ..., sent_ns: int = ...) -> None: ...
    @staticmethod
    def type_name() -> str: ...
    def view(self, name: str) -> npt.NDArray[Any]: ...
    def __eq__(self, other: object) -> bool: ...

class Estimate(ctypes.Structure):
    """Mirror of the Rust `Estimate` (iceoryx2 type `fimrh::Estimate`)."""

    step: int
    sensors: int
    agents: int
    positions: ctypes.Array[Any]
    params: ctypes.Array[Any]
    noise_var: ctypes.Array[Any]
    information: ctypes.Array[Any]
    trace: float
    seconds: float
    sent_ns: int
    def __init__(self, *, step: int = ..., sensors: int = ..., agents: int = ..., positions: Any = ..., params: Any = ..., noise_var: Any = ..., information: Any = ..., trace: float = ..., seconds: float = ..., sent_ns: int = ...) -> None: ...
    @staticmethod
    def type_name() -> str: ...
    def view(self, name: str) -> npt.NDArray[Any]: ...
    def __eq__(self, other: object) -> bool: ...

class Move(ctypes.Structure):
    """Mirror of the Rust `Move` (iceoryx2 type `fimrh::Move`)."""

    step: int
    agent: int
    index: int
    u: ctypes.Array[Any]
    cost: float
    sent_ns: int
    def __init__(self, *, step: int = ..., agent: int = ..., index: int = ..., u: Any = ..., cost: float = ..., sent_ns: int = ...) -> None: ...
    @staticmethod
    def type_name() -> str: ...
    def view(self, name: str) -> npt.NDArray[Any]: ...
    def __eq__(self, other: object) -> bool: ...

class Problem(ctypes.Structure):
    """Mirror of the Rust `Problem` (iceoryx2 type `fimrh::Problem`)."""

    seq: int
    step: int
    agent: int
    sensors: int
    agents: int
    keep_away_len: ctypes.Array[Any]
    positions: ctypes.Array[Any]
    keep_away: ctypes.Array[Any]
    params: ctypes.Array[Any]
    noise_var: ctypes.Array[Any]
    information: ctypes.Array[Any]
    def __init__(self, *, seq: int = ..., step: int = ..., agent: int = ..., sensors: int = ..., agents: int = ..., keep_away_len: Any = ..., positions: Any = ..., keep_away: Any = ..., params: Any = ..., noise_var: Any = ..., information: Any = ...) -> None: ...
    @staticmethod
    def type_name() -> str: ...
    def view(self, name: str) -> npt.NDArray[Any]: ...
    def __eq__(self, other: object) -> bool: ...

class WirePlan(ctypes.Structure):
    """Mirror of the Rust `WirePlan` (iceoryx2 type `fimrh::WirePlan`)."""

    cost: float
    moves: ctypes.Array[Any]
    len: int
    def __init__(self, *, cost: float = ..., moves: Any = ..., len: int = ...) -> None: ...
    @staticmethod
    def type_name() -> str: ...
    def view(self, name: str) -> npt.NDArray[Any]: ...
    def __eq__(self, other: object) -> bool: ...

class Job(ctypes.Structure):
    """Mirror of the Rust `Job` (iceoryx2 type `fimrh::Job`)."""

    seq: int
    id: int
    prefix_len: int
    prefix: ctypes.Array[Any]
    incumbent: WirePlan
    budget_ns: int
    def __init__(self, *, seq: int = ..., id: int = ..., prefix_len: int = ..., prefix: Any = ..., incumbent: WirePlan = ..., budget_ns: int = ...) -> None: ...
    @staticmethod
    def type_name() -> str: ...
    def view(self, name: str) -> npt.NDArray[Any]: ...
    def __eq__(self, other: object) -> bool: ...

class JobResult(ctypes.Structure):
    """Mirror of the Rust `JobResult` (iceoryx2 type `fimrh::JobResult`)."""

    seq: int
    id: int
    worker: int
    best: WirePlan
    leaves: int
    leaves_skipped: int
    subtrees_pruned: int
    finished: int
    lower_bound: float
    def __init__(self, *, seq: int = ..., id: int = ..., worker: int = ..., best: WirePlan = ..., leaves: int = ..., leaves_skipped: int = ..., subtrees_pruned: int = ..., finished: int = ..., lower_bound: float = ...) -> None: ...
    @staticmethod
    def type_name() -> str: ...
    def view(self, name: str) -> npt.NDArray[Any]: ...
    def __eq__(self, other: object) -> bool: ...

MESSAGES: dict[str, type[ctypes.Structure]]

def by_type_name(type_name: str) -> type[ctypes.Structure]: ...
def copy(message: _M) -> _M: ...
