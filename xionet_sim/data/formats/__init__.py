"""Readers (and writers) for the real datasets of the field, behind one small contract.

Each format module exposes::

    NAME: str
    detect(path) -> bool                       # does this folder/file look like the format?
    sequences(path, **options) -> list[Path]   # the sequence units under a dataset root
    survey(path, **options) -> Survey          # optional: units plus what is set aside, and why
    sequence_name(unit, **options) -> str      # the name read(unit) will give (for resuming)
    read(path, **options) -> list[ImuSequence] # a root or one unit; every sequence validated
    write(seqs, out_dir, ...)                  # ronin, tlio, go2csv, rosbag only; atomic

``read`` is strict (the first bad unit raises). The package-wide policy for datasets as they
are shipped (skip what is not a recording, report and skip a recording that fails, never abort
the whole dataset for one item) lives in :mod:`.reading`: ``read_dataset(fmt, path)``.

Modules are imported lazily so that ``import xionet_sim.data.formats`` stays cheap (zarr is
only imported when a GrandTour store is actually read).
"""

from __future__ import annotations

import importlib
from pathlib import Path
from types import ModuleType

from ...errors import ConfigError
from .reading import FAILED, NOT_A_RECORDING, DatasetRead, Skipped, Survey, read_dataset, read_units, survey

__all__ = ["FAILED", "FORMATS", "NOT_A_RECORDING", "DatasetRead", "Skipped", "Survey", "detect_format", "get_format",
           "names", "read_dataset", "read_units", "register_format", "survey"]

FORMAT_MODULES = {
    "tyrex": ".tyrex",
    "ronin": ".ronin",
    "tlio": ".tlio",
    "grandtour": ".grandtour",
    "go2csv": ".go2csv",
    "euroc": ".euroc",
    "rosbag": ".rosbag",
}
"""Format name -> module (a leading dot: in this package). Detection tries them in this order."""

REQUIRED_FUNCTIONS = ("detect", "sequences", "sequence_name", "read")
"""What every format module must define (see the contract above)."""


def names() -> list[str]:
    return list(FORMAT_MODULES)


def register_format(name: str, module: str) -> None:
    """Make ``--format NAME`` (and detection, tried after the built-in formats) use ``module``,
    a dotted import path to a module that follows the contract above. Imported now, so that a
    module that does not follow it is refused here rather than halfway through a conversion."""
    key = str(name).lower()
    if key in FORMAT_MODULES and FORMAT_MODULES[key] != module:
        raise ConfigError(f"register_format: format '{key}' is already registered (module {FORMAT_MODULES[key]})")
    try:
        mod = importlib.import_module(module)
    except ImportError as exc:
        raise ConfigError(f"register_format: field 'module' {module!r} cannot be imported ({exc})") from None
    missing = [f for f in REQUIRED_FUNCTIONS if not callable(getattr(mod, f, None))]
    if missing:
        raise ConfigError(f"register_format: module {module!r} lacks {', '.join(missing)} (see xionet_sim.data.formats)")
    FORMAT_MODULES[key] = module


def get_format(name: str) -> ModuleType:
    """The module implementing format ``name``; ConfigError listing known names otherwise."""
    key = str(name).lower()
    if key not in FORMAT_MODULES:
        raise ConfigError(f"unknown dataset format {name!r}; known formats: {', '.join(FORMAT_MODULES)}")
    return importlib.import_module(FORMAT_MODULES[key], __name__)


class _LazyFormats(dict):
    """``FORMATS[name]`` imports the module on first access."""

    def __missing__(self, key):
        module = get_format(key)
        self[key] = module
        return module

    def __contains__(self, key) -> bool:
        return key in FORMAT_MODULES

    def __iter__(self):
        return iter(FORMAT_MODULES)

    def keys(self):
        return FORMAT_MODULES.keys()


FORMATS: dict[str, ModuleType] = _LazyFormats()


def detect_format(path) -> str | None:
    """The first registered format whose ``detect`` accepts ``path``, or None."""
    path = Path(path)
    for name in FORMAT_MODULES:
        if get_format(name).detect(path):
            return name
    return None
