"""What a flow returns: a frozen result dataclass per command over what ``result.json`` holds.

Every flow of the run layer (``solve``, ``evaluate``, ``train``, ``fuse``,
``evaluate-matrix``, ``render``, ``reproduce``, ``plot``, ``problems``) returns one of
the classes below, named for their command (``SolveRun``, ``TrainRun``...: a finished
run; ``RunResult`` is their base). Its typed fields are the numbers and paths a caller reads most
(``value_mc``, ``controller_path`` as a ``Path``, a matrix's ``mean`` as a numpy
array); the whole record, every key ``result.json`` holds, stays readable by key
(``result["compare"]``), so a result is also a read-only ``Mapping``. The record is a
private deep copy and reading a key gives a copy of its value: changing what was read
changes neither the result nor the file. ``to_dict()`` gives a plain, JSON-ready copy.

``RunResult.of(record)`` builds the class of ``record["command"]``; a record that lacks
one of its class's fields is a bug of the flow, and fails there by name.
"""

from __future__ import annotations

import copy
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np


def _path(v: Any) -> Path | None:
    return None if v is None else Path(v)


def _array(v: Any) -> np.ndarray:
    a = np.array(v, dtype=np.float64)
    a.flags.writeable = False
    return a


def _tuple(v: Any) -> tuple:
    return tuple(v)


def _float(v: Any) -> float | None:
    return None if v is None else float(v)


@dataclass(frozen=True)
class RunResult(Mapping[str, Any]):
    """A finished command: ``command``, its typed fields, and the whole record by key."""

    command: str
    record: Mapping[str, Any] = field(repr=False, compare=False)

    COMMAND: ClassVar[str | None] = None  # the ``command`` value this class is for
    CONVERT: ClassVar[dict[str, Any]] = {}  # field -> conversion of its record value

    # -- a read-only Mapping over the record -------------------------------------------

    def __getitem__(self, key: str) -> Any:
        value = self.record[key]
        return copy.deepcopy(value) if isinstance(value, dict | list) else value

    def __iter__(self) -> Iterator[str]:
        return iter(self.record)

    def __len__(self) -> int:
        return len(self.record)

    def to_dict(self) -> dict[str, Any]:
        """A plain deep copy of the record (what result.json holds)."""
        return copy.deepcopy(dict(self.record))

    # -- building -----------------------------------------------------------------------

    @classmethod
    def of(cls, record: Mapping[str, Any]) -> RunResult:
        """The result class of ``record["command"]`` over a deep copy of ``record``."""
        command = record.get("command")
        kind = _BY_COMMAND.get(command)
        if kind is None:
            raise ValueError(f"no result class for command {command!r}")
        kept = copy.deepcopy(dict(record))
        values = {}
        for f in fields(kind):
            if f.name in ("command", "record"):
                continue
            if f.name not in kept:
                raise KeyError(f"the {command} result lacks {f.name!r}")
            convert = {**_CONVERT_ALL, **kind.CONVERT}.get(f.name)
            values[f.name] = convert(kept[f.name]) if convert else kept[f.name]
        return kind(command=command, record=MappingProxyType(kept), **values)


_CONVERT_ALL = {"run_dir": _path, "result_path": _path, "controller_path": _path,
                "config_path": _path, "metrics_path": _path, "value_mc": _float,
                "stderr_mc": _float, "seconds": _float}


@dataclass(frozen=True)
class _Optimised(RunResult):
    """The fields every optimising command (solve, train, fuse) has."""

    value_mc: float = 0.0  # the returned controller re-scored on fresh episodes
    stderr_mc: float = 0.0
    iterations: int = 0
    seed: int = 0
    seconds: float = 0.0
    resumed: bool = False
    run_dir: Path | None = None
    controller_path: Path | None = None
    result_path: Path | None = None


@dataclass(frozen=True)
class SolveRun(_Optimised):
    """``solve``: G-DICE on a tabular Dec-POMDP."""

    COMMAND: ClassVar[str] = "solve"
    CONVERT: ClassVar[dict[str, Any]] = {"value_exact": _float, "upper_bound_mdp": _float}
    problem: str = ""
    value_exact: float | None = None  # the controller's exact value at the horizon
    upper_bound_mdp: float | None = None  # the fully observable MDP's value (a bound)


@dataclass(frozen=True)
class TrainRun(_Optimised):
    """``train``: a stratagem against one opponent, with its baselines (``compare``)."""

    COMMAND: ClassVar[str] = "train"
    name: str = ""
    opponent: str = ""
    domain: str = ""
    compare: Mapping[str, Any] = field(default_factory=dict, compare=False)


@dataclass(frozen=True)
class FuseRun(_Optimised):
    """``fuse``: a fused controller C(w) (known) or C(w-hat) (sampled)."""

    COMMAND: ClassVar[str] = "fuse"
    CONVERT: ClassVar[dict[str, Any]] = {"stratagem_names": _tuple}
    name: str = ""
    opponent_switching: str = ""
    stratagem_names: tuple[str, ...] = ()
    switch_prior: float = 0.0


@dataclass(frozen=True)
class EvaluateRun(RunResult):
    """``evaluate``: one saved controller's score (and exact value, where there is one)."""

    COMMAND: ClassVar[str] = "evaluate"
    CONVERT: ClassVar[dict[str, Any]] = {"value_exact": _float}
    value_mc: float = 0.0
    stderr_mc: float = 0.0
    episodes: int = 0
    value_exact: float | None = None
    controller_path: Path | None = None
    seconds: float = 0.0


@dataclass(frozen=True)
class MatrixRun(RunResult):
    """``evaluate-matrix``: every controller against every opponent (read-only arrays)."""

    COMMAND: ClassVar[str] = "evaluate-matrix"
    CONVERT: ClassVar[dict[str, Any]] = {"rows": _tuple, "cols": _tuple, "mean": _array,
                                         "stderr": _array}
    rows: tuple[str, ...] = ()
    cols: tuple[str, ...] = ()
    mean: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), compare=False)
    stderr: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), compare=False)
    episodes: int = 0
    run_dir: Path | None = None
    result_path: Path | None = None


@dataclass(frozen=True)
class RenderRun(RunResult):
    """``render``: a replay picture of one episode."""

    COMMAND: ClassVar[str] = "render"
    CONVERT: ClassVar[dict[str, Any]] = {"path": _path}
    path: Path | None = None
    outcome: Mapping[str, int] = field(default_factory=dict, compare=False)  # captures, tags
    # by each team and the episode's length


@dataclass(frozen=True)
class ReproduceRun(RunResult):
    """``reproduce``: the paper's experiments (one master seed, or a ``--seeds`` summary)."""

    COMMAND: ClassVar[str] = "reproduce"
    CONVERT: ClassVar[dict[str, Any]] = {"report": _path}
    report: Path | None = None
    quick: bool = False
    seconds: float = 0.0
    run_dir: Path | None = None
    result_path: Path | None = None

    @property
    def checks(self) -> Mapping[str, bool]:
        """Which of the paper's result shapes held (one master seed; {} for a summary)."""
        return MappingProxyType(dict(self.record.get("checks") or {}))


@dataclass(frozen=True)
class PlotRun(RunResult):
    """``plot``: a run's figures remade from its files."""

    COMMAND: ClassVar[str] = "plot"
    CONVERT: ClassVar[dict[str, Any]] = {"figures": lambda v: tuple(Path(p) for p in v)}
    run_dir: Path | None = None
    figures: tuple[Path, ...] = ()


@dataclass(frozen=True)
class ProblemsRun(RunResult):
    """``problems``: the shipped tabular problems."""

    COMMAND: ClassVar[str] = "problems"
    CONVERT: ClassVar[dict[str, Any]] = {"problems": _tuple}
    problems: tuple = ()


_BY_COMMAND: dict[str, type[RunResult]] = {
    c.COMMAND: c for c in (SolveRun, TrainRun, FuseRun, EvaluateRun, MatrixRun,
                           RenderRun, ReproduceRun, PlotRun, ProblemsRun)}
