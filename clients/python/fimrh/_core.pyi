"""Type stubs of fimrh._core, the Rust extension (clients/python/src/lib.rs)."""

from collections.abc import Mapping, Sequence
from os import PathLike
from typing import Any, Optional, Union

import numpy as np
import numpy.typing as npt

__version__: str
N_MOVES: int
MAX_HORIZON: int
METHODS: list[str]

ArrayIn = npt.ArrayLike
"""Anything numpy reads as float64: an array, nested lists, tuples."""
Array = npt.NDArray[np.float64]
"""A read-only float64 array."""

class InvalidInput(ValueError):
    """An input fimrh refuses; the message names it, as the CLI's does."""

class PlanFailed(RuntimeError):
    """A planning step or a simulation that could not go on."""

class Config:
    """A validated fimrh configuration (the TOML of `fimrh config`)."""

    @staticmethod
    def paper() -> Config:
        """The embedded paper configuration (config/paper.toml)."""
    @staticmethod
    def from_toml(text: str) -> Config:
        """Parse and validate TOML text."""
    @staticmethod
    def from_file(path: Union[str, PathLike[str]]) -> Config:
        """Read, parse and validate a config file."""
    def with_values(self, values: Mapping[str, Any]) -> Config:
        """This config with each dotted key set (`{"planner.horizon": 3}`), validated."""
    def get(self, key: str) -> Any:
        """The value at a dotted key (`"planner.horizon"`)."""
    def to_toml(self) -> str:
        """The config as TOML text."""
    @property
    def ranges(self) -> Array:
        """The parameter box, (5, 2): low and high of γ, K, s_x, s_y, s_z."""
    @property
    def prior(self) -> Array:
        """The prior information block of the parameter box, (5, 5)."""
    @property
    def steps(self) -> int: ...
    @property
    def sensors(self) -> int: ...
    @property
    def agents(self) -> int: ...
    @property
    def realizations(self) -> int: ...
    @property
    def method(self) -> str: ...
    def __eq__(self, other: object) -> bool: ...

class World:
    """One realization's world: the true sensors and the agents."""

    def __init__(self, config: Config, realization: int = 0) -> None: ...
    @property
    def truth(self) -> Array:
        """The true parameters, (n, 5)."""
    @property
    def noise_var(self) -> Array:
        """The sensors' noise variances (dB²), (n,)."""
    @property
    def agents(self) -> Array:
        """Where the agents are now, (agents, 3)."""
    def measure(self, agent: int) -> Array:
        """Agent `agent` measures every sensor: RSS (dB), (n,)."""
    def apply(self, moves: Sequence[int]) -> None:
        """Move every agent by its move index (0..24)."""

class Estimate:
    """The estimate after one step."""

    @property
    def params(self) -> Array:
        """θ̂ of every sensor, (n, 5)."""
    @property
    def information(self) -> Array:
        """The accumulated information at θ̂ (prior included), (n, 5, 5)."""
    @property
    def sd(self) -> Array:
        """√diag(F⁻¹) of every sensor, (n, 5)."""
    @property
    def cost(self) -> float:
        """Σ_j tr F_j⁻¹ at θ̂."""
    @property
    def capped(self) -> int:
        """Sensors whose fit stopped at the iteration cap."""

class Estimator:
    """The closed loop's estimator, fed one step at a time."""

    def __init__(self, config: Config, noise_var: ArrayIn) -> None: ...
    def step(self, positions: ArrayIn, rss: ArrayIn) -> Estimate:
        """Take one step's measurements, positions (a, 3) and rss (a, n), and re-estimate."""
    @property
    def steps(self) -> int: ...

class Plan:
    """One planning step's answer."""

    @property
    def moves(self) -> list[int]:
        """The planned move indices (0..24)."""
    @property
    def displacements(self) -> Array:
        """The planned displacements (m), (T, 3)."""
    @property
    def cost(self) -> float: ...
    @property
    def gap(self) -> Optional[float]:
        """The certified gap of a search its deadline stopped; None when it finished."""
    @property
    def leaves(self) -> int: ...
    @property
    def leaves_skipped(self) -> int: ...
    @property
    def subtrees_pruned(self) -> int: ...

class Simulation:
    """Everything one simulated realization produced (what `fimrh sim` writes)."""

    @property
    def method(self) -> str: ...
    @property
    def truth(self) -> Array:
        """(n, 5)"""
    @property
    def noise_var(self) -> Array:
        """(n,)"""
    @property
    def positions(self) -> Array:
        """(steps, agents, 3)"""
    @property
    def rss(self) -> Array:
        """(steps, agents, n)"""
    @property
    def estimates(self) -> Array:
        """(steps, n, 5)"""
    @property
    def costs(self) -> Array:
        """tr F⁻¹ at the estimate after each step, (steps,)."""
    @property
    def plan_seconds(self) -> Array: ...
    @property
    def estimate_seconds(self) -> Array: ...
    @property
    def capped(self) -> list[int]: ...
    @property
    def trace_crlb_at_truth(self) -> float: ...
    @property
    def trace_crlb_at_estimate(self) -> float: ...
    @property
    def trace_crlb_at_truth_without_prior(self) -> float: ...
    @property
    def errors(self) -> Array:
        """Per sensor: location error (m), |γ̂ − γ|, |K̂ − K| (dB); (n, 3)."""
    @property
    def leaves(self) -> int: ...
    @property
    def leaves_skipped(self) -> int: ...
    @property
    def plans(self) -> list[Array]:
        """Per planning step, (agents, T + 1, 3): the positions each agent's plan flies
        through, from where it measured."""

def mean_rss(params: ArrayIn, positions: ArrayIn) -> Array:
    """The mean RSS (dB) of every sensor at every position, (m, n)."""

def fisher_information(
    params: ArrayIn,
    noise_var: ArrayIn,
    positions: ArrayIn,
    prior: Optional[ArrayIn] = None,
) -> Array:
    """The Fisher information of one measurement from each position, per sensor, (n, 5, 5)."""

def cost(information: ArrayIn, criterion: str = "a_optimal") -> float:
    """The planner's cost of the information (a_optimal, d_optimal or e_optimal)."""

def crlb_sd(information: ArrayIn) -> Array:
    """√diag(F⁻¹) of every sensor, (n, 5)."""

def plan(
    config: Config,
    position: ArrayIn,
    params: ArrayIn,
    noise_var: ArrayIn,
    information: ArrayIn,
    *,
    step: int = 0,
    method: Optional[str] = None,
    seed: int = 0,
    threads: Optional[int] = None,
) -> Plan:
    """One planning step of the config's planner, on the parameters given."""

def plan_problem(text: str, *, threads: Optional[int] = None) -> Plan:
    """One planning step from a problem file's JSON text (`fimrh plan --problem`)."""

def simulate(
    config: Config,
    *,
    realization: int = 0,
    method: Optional[str] = None,
    threads: Optional[int] = None,
) -> Simulation:
    """Run one realization in process, as `fimrh sim` does."""
