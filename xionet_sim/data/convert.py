"""Real dataset -> native store: read unit by unit, resample, validate, add; one code path for
``xionet-sim data convert`` and the benchmark harness.

The split is an explicit policy (:class:`HashSplit` or :class:`FixedSplit`), never a side effect
of reading order: with :class:`HashSplit` a sequence lands in the same split whatever else is
converted with it, because it depends only on the name and the seed. A split the source
declares (TLIO's and RoNIN's lists) wins over the hash when ``honour_declared`` is set.

Writes are atomic: a new store is built in a temporary folder beside ``dst`` and renamed into
place when the loop ends; converting into an existing store adds sequences one by one (each
write atomic) and skips those already there, so an interrupted convert resumes where it stopped;
a sequence whose file does not match the manifest's size and sha256 (missing, truncated,
altered) is not "there": it is converted again and counted in :attr:`ConvertReport.repaired`.
Recordings that fail are reported in :attr:`ConvertReport.skipped` (see ``formats.reading``) and
the rest convert; ``strict=True`` aborts on the first one and leaves no new store.
"""

from __future__ import annotations

import hashlib
import sys
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import ConfigError, StoreError
from . import formats
from .formats._common import atomic_dir
from .sequence import CANONICAL_RATE_HZ, resample, validate
from .store import SPLITS, DatasetStore


@dataclass(frozen=True)
class HashSplit:
    """``sha256(f"{seed}:{name}") % 100``: below ``train_below`` train, below ``val_below`` val,
    else test (defaults 70 / 85: a 70/15/15 split)."""

    seed: int = 0
    train_below: int = 70
    val_below: int = 85
    honour_declared: bool = True

    def __call__(self, name: str, declared: str | None = None) -> str:
        if self.honour_declared and declared in SPLITS:
            return declared
        k = int(hashlib.sha256(f"{self.seed}:{name}".encode()).hexdigest(), 16) % 100
        return "train" if k < self.train_below else "val" if k < self.val_below else "test"


@dataclass(frozen=True)
class FixedSplit:
    """Every sequence into one split."""

    split: str

    def __post_init__(self):
        if self.split not in SPLITS:
            raise ConfigError(f"split {self.split!r}: expected one of {', '.join(SPLITS)}")

    def __call__(self, name: str, declared: str | None = None) -> str:
        return self.split


@dataclass
class ConvertReport:
    written: int = 0
    already_present: int = 0
    repaired: int = 0  # written again because the stored file was missing or damaged
    without_ground_truth: int = 0
    skipped: list = field(default_factory=list)  # formats.Skipped
    sequences: int = 0

    @property
    def failed(self) -> list:
        return [s for s in self.skipped if s.kind == formats.FAILED]


def check_reader_options(fmt, options: dict) -> None:
    """Reject reader options the format does not take (a typo must not be ignored)."""
    import inspect

    params = inspect.signature(fmt.read).parameters
    known = [n for n, p in params.items() if n != "path" and p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL)]
    for key in options:
        if key not in known:
            raise ConfigError(f"--option {key}: not an option of the {fmt.NAME} reader (options: {', '.join(known) or 'none'})")


def convert(fmt_name: str, src: Path, dst: Path, rate: float = CANONICAL_RATE_HZ, split=None, overwrite: bool = False,
            options: dict | None = None, strict: bool = False, require_ground_truth: bool = False,
            info: dict | None = None, progress: bool = True) -> ConvertReport:
    """Convert the dataset ``src`` (format ``fmt_name``) into the store ``dst``.

    ``split`` is a policy called as ``split(name, declared)`` (default :class:`HashSplit`);
    ``require_ground_truth`` drops sequences with nothing to score against (counted).
    """
    fmt = formats.get_format(fmt_name)
    options = dict(options or {})
    split = split or HashSplit()
    src, dst = Path(src), Path(dst)
    if not src.exists():
        raise StoreError(f"{src}: no such file or folder")
    if rate <= 0:
        raise ConfigError(f"--rate {rate}: expected a positive rate in Hz")
    check_reader_options(fmt, options)
    found = formats.survey(fmt, src, **options)
    report = ConvertReport(skipped=list(found.skipped))
    conversion = {"source_format": fmt_name, "source_path": str(src.resolve()), "rate_hz": rate,
                  "split": _describe_split(split), "options": options}
    store_info = {"source_format": fmt_name, "source_path": str(src.resolve()),
                  "conversion": {k: conversion[k] for k in ("rate_hz", "split", "options")},
                  "conversions": [conversion], "created_by": "xionet-sim data convert", **(info or {})}

    def fill(store: DatasetStore) -> None:
        damaged = {p.name for p in store.verify()}

        def present(name: str) -> bool:
            return not overwrite and name in store.entries and name not in damaged

        todo = [u for u in found.units if not present(fmt.sequence_name(u, **options))]
        report.already_present += len(found.units) - len(todo)
        for _, seqs, skipped in formats.read_units(fmt, _progress(todo, progress), strict=strict, **options):
            if skipped is not None:
                report.skipped.append(skipped)
            for seq in seqs:
                if present(seq.name):
                    report.already_present += 1
                    continue
                if require_ground_truth and not seq.has_ground_truth:
                    report.without_ground_truth += 1
                    continue
                out = resample(seq, rate)
                validate(out, where=seq.source.get("path") or seq.name)
                chosen = split(seq.name, seq.meta.get("split"))
                out.meta["split"] = chosen
                store.add(out, chosen)
                report.written += 1
                if seq.name in damaged:
                    report.repaired += 1
                    damaged.discard(seq.name)

    if DatasetStore.is_store(dst):
        store = DatasetStore(dst)
        store.set_info(conversions=list(store.info.get("conversions", [])) + [conversion])
        fill(store)
    else:
        if dst.exists() and (not dst.is_dir() or any(dst.iterdir())):
            raise StoreError(f"{dst}: exists and is not a dataset store; choose a new destination")
        with atomic_dir(dst) as work:
            fill(DatasetStore(work, create=True, info=store_info))
    report.sequences = len(DatasetStore(dst))
    return report


def _describe_split(split) -> str | dict:
    if isinstance(split, FixedSplit):
        return split.split
    if isinstance(split, HashSplit):
        return {"hash_seed": split.seed, "train_below": split.train_below, "val_below": split.val_below,
                "honour_declared": split.honour_declared}
    return repr(split)


def _progress(items, enabled: bool):
    if not enabled or not sys.stderr.isatty():
        return items
    from tqdm import tqdm

    return tqdm(items, desc="convert", unit="seq")
