"""The one policy every reader follows for a dataset as it is shipped: one odd item never aborts it.

Upstream trees hold more than recordings (Tyrex's ``calib_*`` folders beside its walks, a
RoNIN folder whose ``info.json`` was lost, a TLIO list naming a folder that was never copied).
A format's ``survey(path)`` sorts what it finds into units to read and :class:`Skipped` items
that are not recordings; :func:`read_dataset` then reads unit by unit and turns a unit that
fails validation into another :class:`Skipped` with the reader's one-line reason (file, field,
what was expected). Callers decide what a failure means: ``strict=True`` raises the first one
(``data convert --strict``, for pipelines that must not lose a sequence silently); the default
reads everything that can be read and reports the rest in the summary.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType

from ...errors import DataFormatError

NOT_A_RECORDING = "not a recording"
"""Skipped on purpose: a calibration folder, a stray folder; never an error, even when strict."""
FAILED = "failed"
"""A recording the reader could not read or that failed validation; an error under strict."""


@dataclass(frozen=True)
class Skipped:
    """One item of a dataset that yielded no sequence, and why."""

    path: str
    kind: str
    reason: str

    def to_json(self) -> dict:
        return {"path": self.path, "kind": self.kind, "reason": self.reason}

    def line(self) -> str:
        """One line for a listing (a failure's reason already names its file)."""
        return f"skipped ({self.kind}): {self.reason if self.kind == FAILED else self.path + ': ' + self.reason}"


@dataclass
class Survey:
    """What a format found under a dataset root: the units to read, and what it set aside."""

    units: list[Path]
    skipped: list[Skipped] = field(default_factory=list)


@dataclass
class DatasetRead:
    """The sequences read from a dataset, with everything skipped and why."""

    sequences: list = field(default_factory=list)
    skipped: list[Skipped] = field(default_factory=list)

    @property
    def failed(self) -> list[Skipped]:
        return [s for s in self.skipped if s.kind == FAILED]

    def summary(self) -> str:
        not_rec = len(self.skipped) - len(self.failed)
        return (f"read {len(self.sequences)} sequence(s); skipped {not_rec} item(s) that are not recordings "
                f"and {len(self.failed)} recording(s) that failed")


def survey(fmt: ModuleType, path, **options) -> Survey:
    """The format's own survey, or its ``sequences`` list for formats with nothing to set aside."""
    if hasattr(fmt, "survey"):
        return fmt.survey(Path(path), **options)
    return Survey(list(fmt.sequences(Path(path), **options)))


def read_units(fmt: ModuleType, units, strict: bool = False, **options) -> Iterator[tuple[Path, list, Skipped | None]]:
    """``(unit, sequences, None)`` per readable unit, ``(unit, [], Skipped)`` per failed one."""
    for unit in units:
        try:
            seqs = fmt.read(unit, **options)
        except DataFormatError as exc:
            if strict:
                raise
            yield unit, [], Skipped(str(unit), FAILED, str(exc))
            continue
        yield unit, seqs, None


def read_dataset(fmt: ModuleType, path, strict: bool = False, **options) -> DatasetRead:
    """Every sequence under ``path`` that reads and validates; the rest in ``skipped``."""
    found = survey(fmt, path, **options)
    out = DatasetRead(skipped=list(found.skipped))
    for _, seqs, skipped in read_units(fmt, found.units, strict=strict, **options):
        out.sequences.extend(seqs)
        if skipped is not None:
            out.skipped.append(skipped)
    if not out.sequences and out.failed and not strict:
        first = out.failed[0]
        raise DataFormatError(path, None, f"no recording could be read ({len(out.failed)} failed; first: {first.reason})")
    return out
