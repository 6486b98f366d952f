"""Type stubs of ``flexarm`` (units: SI; frequencies in Hz)."""

import os
from typing import Any, Callable, Dict, List, Literal, Mapping, NamedTuple, Optional, Sequence, Tuple, Union

import numpy as np
from numpy.typing import NDArray

__version__: str

# The conditions a function takes: one, or "both" (pinned-free and
# clamped-free) or "all" (with servo) where several are computed.
Condition = Literal["pinned-free", "clamped-free", "servo"]
Conditions = Literal["both", "all", "pinned-free", "clamped-free", "servo"]

class ConfigError(ValueError):
    @property
    def key(self) -> Optional[str]:
        """The scenario key at fault, e.g. ``"link[1].length"``, or None."""

class ModelError(RuntimeError): ...

class Scenario:
    @staticmethod
    def default() -> "Scenario": ...
    @staticmethod
    def from_toml(path: Any) -> "Scenario": ...
    @staticmethod
    def from_str(text: str, source: str = "<string>") -> "Scenario": ...
    @staticmethod
    def example(name: str) -> "Scenario": ...
    @staticmethod
    def from_dict(tables: Mapping[str, Any], source: str = "<dict>") -> "Scenario": ...
    def to_dict(self) -> Dict[str, Any]: ...
    def to_toml(self) -> str: ...
    def __getitem__(self, key: str) -> Any: ...
    def __eq__(self, other: object) -> bool: ...
    def with_(self, **keys: Any) -> "Scenario": ...
    @property
    def name(self) -> str: ...
    @property
    def source(self) -> str: ...
    @property
    def joints(self) -> int: ...
    @property
    def duration(self) -> float:
        """Simulated time, s."""
    @property
    def sample_interval(self) -> float:
        """Sample interval, s."""
    @property
    def samples(self) -> int: ...

class Columns(Dict[str, NDArray[np.float64]]):
    condition: Optional[str]
    summary: Dict[str, Any]
    @property
    def time(self) -> NDArray[np.float64]: ...
    @property
    def units(self) -> Dict[str, str]: ...
    @property
    def descriptions(self) -> Dict[str, str]: ...
    def to_pandas(self) -> Any: ...
    def to_xarray(self) -> Any: ...
    def _repr_html_(self) -> str: ...

class Modes(List[Dict[str, Any]]):
    def to_pandas(self) -> Any: ...

class StateSpace(NamedTuple):
    a: NDArray[np.float64]
    b: NDArray[np.float64]
    c: NDArray[np.float64]
    d: NDArray[np.float64]
    states: List[str]
    inputs: List[str]
    outputs: List[str]
    def to_control(self) -> Any: ...

VarySpec = Union[str, Tuple[float, float, int], Sequence[float]]

def modes(scenario: Scenario, bc: Conditions = "both") -> Dict[str, Modes]: ...
def run(
    scenario: Scenario,
    bc: Conditions = "both",
    controller: Optional[Callable[[float, Any], Sequence[float]]] = None,
    inputs: Optional[Any] = None,
    commands: Optional[Any] = None,
) -> Dict[str, Columns]: ...
def statespace(scenario: Scenario, bc: Condition) -> StateSpace: ...
def fmu(scenario: Scenario, bc: Condition, path: Union[str, "os.PathLike[str]"]) -> Dict[str, List[str]]: ...
def lqr(
    scenario: Scenario,
    bc: Condition,
    q_angle: float = ...,
    q_rate: float = ...,
    q_modes: float = ...,
    r: float = ...,
    rate_hz: Optional[float] = ...,
    max_frequency_hz: Optional[float] = ...,
) -> Dict[str, Any]: ...
def kalman(
    scenario: Scenario,
    bc: Condition,
    sensors: Mapping[str, float],
    torque_noise: float = ...,
    rate_hz: Optional[float] = ...,
    max_frequency_hz: Optional[float] = ...,
) -> Dict[str, Any]: ...
def shaper(scenario: Scenario, bc: Condition, kind: str = ..., modes: int = ..., tolerance: float = ...) -> Dict[str, Any]: ...
def locus(
    scenario: Scenario,
    gains: Optional[Sequence[float]] = None,
    kd: Optional[float] = None,
    kd_ratio: Optional[float] = None,
) -> Dict[str, Any]: ...
def sweep(
    scenario: Scenario, vary: Mapping[str, VarySpec], client: Optional[Any] = None, tasks: Optional[int] = None
) -> Any: ...
