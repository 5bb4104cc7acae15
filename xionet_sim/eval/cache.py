"""Content-addressed caching of benchmark stages, so a re-run only redoes what changed.

A stage's key is the hash of everything that determines its output: its own configuration, the
source of the code that computes it (:func:`source_fingerprint`: editing the simulator
regenerates the simulated data, editing a model retrains it) and the keys of the stages it
consumes (a training run's key includes its datasets' keys, an evaluation's key includes its
checkpoint's key). Outputs live in ``CACHE/<kind>/<key>/`` and count as done only when the
stage's ``done.json`` marker is there, which is written last.
"""

from __future__ import annotations

import functools
import hashlib
import json
import shutil
from pathlib import Path
from typing import Any

from .. import __version__
from ..data.store import write_json_atomic

DONE = "done.json"


PACKAGE_ROOT = Path(__file__).resolve().parents[1]
"""The installed ``xionet_sim`` folder, whose sources :func:`source_fingerprint` hashes."""


@functools.cache
def source_fingerprint(*parts: str) -> str:
    """A hash of the package sources under ``parts`` (folders or files relative to the package,
    e.g. ``"sim"``, ``"assets"``, ``"frames.py"``): Python files and MJCF assets, by path and
    content. Part of a stage key, so that a cached stage is redone when its code changes."""
    h = hashlib.sha256()
    for part in parts:
        base = PACKAGE_ROOT / part
        files = [base] if base.is_file() else sorted(p for p in base.rglob("*") if p.suffix in (".py", ".xml"))
        if not files or not all(f.is_file() for f in files):
            raise FileNotFoundError(f"source_fingerprint: no sources at {base}")
        for f in files:
            h.update(str(f.relative_to(PACKAGE_ROOT)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def content_key(*parts: Any) -> str:
    """A short stable hash of JSON-serialisable parts (and the package version)."""
    blob = json.dumps([__version__, *parts], sort_keys=True, default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


class StageCache:
    """Directories per (kind, key) under ``root``."""

    def __init__(self, root: str | Path):
        self.root = Path(root)

    def dir(self, kind: str, key: str) -> Path:
        return self.root / kind / key

    def done(self, kind: str, key: str) -> dict | None:
        marker = self.dir(kind, key) / DONE
        if marker.is_file():
            return json.loads(marker.read_text())
        return None

    def fresh(self, kind: str, key: str) -> Path:
        """An empty directory for a stage that is about to run (stale partial output removed)."""
        d = self.dir(kind, key)
        if d.exists() and not (d / DONE).is_file():
            shutil.rmtree(d)
        d.mkdir(parents=True, exist_ok=True)
        return d

    def finish(self, kind: str, key: str, record: dict) -> dict:
        write_json_atomic(self.dir(kind, key) / DONE, record)
        return record
