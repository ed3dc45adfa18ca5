"""The one protocol of every result a user gets (issue 29): a solve of a program
(``dmocc.program.MathematicalProgramResult``), of a grasp (``dmocc.solution.GraspSolution``),
of a synergy closure (``synergies.closure.ClosureResult``) and a forward simulation
(``dmocc.simulate.Trajectory``) all have

- ``success``, ``status``, ``iterations`` (an ``int``) and ``solve_time`` (s);
- ``violations()``: the largest violation per constraint group, worst first, as
  :class:`Violation`; ``max_violation``: the largest of them (0 when there are none);
- ``value(name_or_expression)``: an array of the result by name (or, where the result knows
  its program, the value of a CasADi expression of the program's variables);
- ``save(directory)`` and ``cls.load(directory)``: ``metadata.json`` (numbers and text a
  person or another tool can read) and ``arrays.npz`` (the arrays by name), written
  atomically: a directory that has ``metadata.json`` is complete.

The helpers below write and read such directories and turn violations into JSON and back.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class Violation:
    """Largest violation of a constraint group: ``amount``, the ``label`` of the worst
    constraint (e.g. "node 12"), the row within it and how many constraints the group has."""

    group: str
    amount: float
    label: str
    row: int
    count: int

    def __str__(self) -> str:
        return f"{self.group}: {self.amount:.3e} at {self.label} (row {self.row}; {self.count} constraints)"


@runtime_checkable
class Result(Protocol):
    """What every result a user gets has (module docstring)."""

    success: bool
    status: str
    solve_time: float

    @property
    def iterations(self) -> int: ...

    def violations(self) -> list[Violation]: ...

    @property
    def max_violation(self) -> float: ...

    def value(self, name_or_expression) -> Any: ...

    def save(self, directory: str | Path) -> Path: ...


class GroupViolations:
    """``violations()`` and ``max_violation`` of a result that keeps its largest violation per
    constraint group in ``group_violations`` (a list of :class:`Violation`)."""

    group_violations: list[Violation]

    def violations(self) -> list[Violation]:
        """Largest violation per constraint group, worst first."""
        return sorted(self.group_violations, key=lambda v: -v.amount)

    @property
    def max_violation(self) -> float:
        return largest(self.group_violations)


class ResultFileError(ValueError):
    """A result directory whose files cannot be read (the message names the file)."""


def largest(violations) -> float:
    return max((v.amount for v in violations), default=0.0)


def violation_records(violations) -> list[dict]:
    """The violations as JSON records (``metadata.json``'s ``violations``)."""
    return [asdict(v) for v in violations]


def violations_from_records(records) -> list[Violation]:
    """The inverse of :func:`violation_records` (records without ``row``/``count`` get 0 and 1)."""
    return [Violation(str(r["group"]), float(r["amount"]), str(r.get("label", "")), int(r.get("row", 0)),
                      int(r.get("count", 1))) for r in records]


def array_value(arrays: dict[str, np.ndarray], name, what: str) -> np.ndarray:
    """``arrays[name]``, or a ``KeyError`` that lists the names ``what`` has."""
    if isinstance(name, str) and name in arrays:
        return arrays[name]
    raise KeyError(f"{what} has no array {name!r}; arrays: {sorted(arrays)}")


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"{type(o).__name__} is not JSON serialisable")


def write_result(directory: str | Path, kind: str, meta: dict, arrays: dict[str, np.ndarray]) -> Path:
    """Write ``meta`` (with ``"format": kind``) to ``metadata.json`` and ``arrays`` to
    ``arrays.npz`` in ``directory`` (created): the arrays first, each file through a temporary
    name, so that a directory with ``metadata.json`` is complete."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / "metadata.json.tmp"
    tmp.write_text(json.dumps({**meta, "format": kind}, indent=2, default=_json_default))
    with open(out / "arrays.npz.tmp", "wb") as f:
        np.savez_compressed(f, **{k: np.asarray(v) for k, v in arrays.items()})
    (out / "arrays.npz.tmp").replace(out / "arrays.npz")
    tmp.replace(out / "metadata.json")
    return out


def read_result(directory: str | Path, kind: str, keys: tuple[str, ...] = ()) -> tuple[dict, dict[str, np.ndarray]]:
    """``(metadata, arrays)`` of a directory :func:`write_result` wrote; a
    :class:`ResultFileError` naming the file when one is missing, cut short, of another kind
    (``format`` other than ``kind``; files without ``format`` are accepted) or without one of
    ``keys``."""
    path = Path(directory)
    meta_file = path / "metadata.json"
    if not meta_file.is_file():
        raise FileNotFoundError(f"{path} is not a saved result (no metadata.json)")
    try:
        meta = json.loads(meta_file.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ResultFileError(f"{meta_file}: not a complete JSON file ({err})") from None
    if meta.get("format", kind).split("/")[0] != kind.split("/")[0]:
        raise ResultFileError(f"{meta_file}: a {meta['format']!r} result, not a {kind!r} one")
    missing = [k for k in keys if k not in meta]
    if missing:
        raise ResultFileError(f"{meta_file}: not a {kind!r} result's metadata (no {', '.join(missing)})")
    arrays_file = path / "arrays.npz"
    try:
        with np.load(arrays_file) as data:
            arrays = {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise ResultFileError(f"{arrays_file}: missing (the result's arrays)") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
        raise ResultFileError(f"{arrays_file}: unreadable, perhaps cut short ({type(err).__name__}: {err})") from None
    return meta, arrays
