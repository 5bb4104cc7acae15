"""The native on-disk dataset: one HDF5 file per sequence plus a JSON manifest.

Layout of a store directory::

    DIR/manifest.json          schema version, dataset provenance, one entry per sequence
    DIR/sequences/NAME.h5      arrays of one ImuSequence (attrs: schema, name, platform, meta, source)

One file per sequence keeps writes small and atomic (a generator killed mid-run leaves every
finished sequence intact and resumes from there), lets workers write in parallel, and lets a
torch Dataset open only the files it reads. Every write goes to a temporary name in the same
directory and is renamed into place, so a killed write leaves nothing behind.

The manifest is trusted, the files are checked: each entry records the ``size`` and
``sha256`` of its file, computed from the temporary file just before the rename.
:meth:`DatasetStore.check` compares a file with its entry (missing, other size, other hash);
``generate`` and ``data convert`` redo what fails it, ``data info`` and ``data verify``
report it. Entries of stores written before checksums (manifest schema 1) have neither: they
pass when the file opens as HDF5.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ..errors import StoreError
from .sequence import TIME_ALIGNED_FIELDS, ImuSequence

SCHEMA_VERSION = 1
"""Version of the sequence file layout."""
MANIFEST_VERSION = 2
"""Version of the manifest layout (2: entries carry ``size`` and ``sha256``); 1 is still read."""
MANIFEST = "manifest.json"
SEQUENCE_DIR = "sequences"
SPLITS = ("train", "val", "test")


_UMASK = os.umask(0)
os.umask(_UMASK)  # the process umask, read once at import: setting it again per call would race other threads


def usual_mode(path: str | os.PathLike) -> None:
    """Give ``path`` the permissions a plain ``open``/``mkdir`` would have (0666 / 0777 less
    the umask): ``tempfile`` creates its files 0600 and folders 0700, which, renamed into
    place, would hide a dataset from everyone but its writer."""
    os.chmod(path, (0o777 if os.path.isdir(path) else 0o666) & ~_UMASK)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = ""):
    """Yield a temporary path beside ``path``; rename it onto ``path`` only on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix + ".tmp", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        usual_mode(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_json_atomic(path: str | os.PathLike, obj: Any) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n", encoding="utf-8")


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")


# ---- one sequence <-> one HDF5 file --------------------------------------------------------

def write_sequence(path: str | os.PathLike, seq: ImuSequence) -> tuple[int, str]:
    """Write ``seq`` to ``path`` atomically; return the file's ``(size, sha256)``.
    Byte-identical output for identical input."""
    # track_order and no timestamps keep the bytes a function of the content alone
    with atomic_path(path, ".h5") as tmp:
        with h5py.File(tmp, "w", track_order=True, libver=("earliest", "v110")) as f:
            f.attrs["schema_version"] = SCHEMA_VERSION
            f.attrs["name"] = seq.name
            f.attrs["platform"] = seq.platform
            f.attrs["meta"] = json.dumps(seq.meta, sort_keys=True, default=_json_default)
            f.attrs["source"] = json.dumps(seq.source, sort_keys=True, default=_json_default)
            for key, value in seq.arrays().items():
                value = np.asarray(value)
                f.create_dataset(key, data=value, track_times=False)
        digest = file_digest(tmp)  # of the bytes about to be renamed into place
    return digest


def file_digest(path: str | os.PathLike) -> tuple[int, str]:
    """``(size in bytes, sha256 hex)`` of a file."""
    h, size = hashlib.sha256(), 0
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
            size += len(chunk)
    return size, h.hexdigest()


def read_sequence(path: str | os.PathLike) -> ImuSequence:
    path = Path(path)
    if not path.is_file():
        raise StoreError(f"{path}: no such sequence file")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise StoreError(f"{path}: not a readable HDF5 file ({exc})") from None
    with f:
        version = f.attrs.get("schema_version")
        if version is None:
            raise StoreError(f"{path}: field 'schema_version' missing: not an xionet-sim sequence file")
        if int(version) > SCHEMA_VERSION:
            raise StoreError(f"{path}: field 'schema_version' is {int(version)}, this xionet-sim reads up to {SCHEMA_VERSION}")
        for required in ("t", "gyro", "accel"):
            if required not in f:
                raise StoreError(f"{path}: field '{required}' missing")
        kwargs: dict[str, Any] = {"t": f["t"][()]}
        for name in TIME_ALIGNED_FIELDS:
            if name in f:
                kwargs[name] = f[name][()]
        extras = {k: f["extras"][k][()] for k in f["extras"]} if "extras" in f else {}
        return ImuSequence(
            name=str(f.attrs["name"]),
            platform=str(f.attrs["platform"]),
            extras=extras,
            meta=json.loads(f.attrs.get("meta", "{}")),
            source=json.loads(f.attrs.get("source", "{}")),
            **kwargs,
        )


# ---- a directory of sequences --------------------------------------------------------------

@dataclass
class ManifestEntry:
    name: str
    file: str
    platform: str
    split: str
    duration_s: float
    samples: int
    rate_hz: float
    has_ground_truth: bool
    source: dict
    size: int | None = None
    sha256: str | None = None

    @classmethod
    def of(cls, seq: ImuSequence, split: str, file: str, digest: tuple[int, str] | None = None) -> ManifestEntry:
        return cls(
            name=seq.name,
            file=file,
            platform=seq.platform,
            split=split,
            duration_s=round(seq.duration, 6),
            samples=len(seq),
            rate_hz=round(seq.rate_hz, 3),
            has_ground_truth=seq.has_ground_truth,
            source=seq.source,
            size=None if digest is None else int(digest[0]),
            sha256=None if digest is None else digest[1],
        )


_ENTRY_TYPES: dict[str, tuple[tuple[type, ...], str]] = {
    "name": ((str,), "a string"), "file": ((str,), "a string"), "platform": ((str,), "a string"),
    "split": ((str,), "a string"), "duration_s": ((int, float), "a number"), "samples": ((int,), "an integer"),
    "rate_hz": ((int, float), "a number"), "has_ground_truth": ((bool,), "true or false"),
    "source": ((dict,), "an object"), "size": ((int, type(None)), "an integer or null"),
    "sha256": ((str, type(None)), "a hex string or null"),
}
_REQUIRED_ENTRY_FIELDS = ("name", "file", "platform", "split", "duration_s", "samples", "rate_hz",
                          "has_ground_truth", "source")

MISSING, DAMAGED = "missing", "damaged"


@dataclass(frozen=True)
class FileProblem:
    """A manifest entry whose file does not match it: ``kind`` is ``missing`` or ``damaged``."""

    name: str
    file: str
    kind: str
    detail: str

    def to_json(self) -> dict:
        return {"name": self.name, "file": self.file, "kind": self.kind, "detail": self.detail}


class DatasetStore:
    """A directory of sequence files and the manifest that indexes them.

    The manifest is rewritten atomically after each added sequence, so a reader never sees a
    manifest that names a file that is not there.
    """

    def __init__(self, root: str | os.PathLike, create: bool = False, info: dict | None = None):
        self.root = Path(root)
        self._manifest_path = self.root / MANIFEST
        if self._manifest_path.is_file():
            self._load()
        elif create:
            self.info = dict(info or {})
            self.entries: dict[str, ManifestEntry] = {}
            self._save()
        else:
            raise StoreError(f"{self.root}: no {MANIFEST}: not an xionet-sim dataset (create one with 'xionet-sim data convert' or 'xionet-sim generate')")
        if info and create:
            self.info.update(info)
            self._save()

    @classmethod
    def is_store(cls, path: str | os.PathLike) -> bool:
        return (Path(path) / MANIFEST).is_file()

    def _load(self) -> None:
        where = self._manifest_path
        try:
            text = self._manifest_path.read_text(encoding="utf-8")
            data = json.loads(text)
        except UnicodeDecodeError as exc:
            raise StoreError(f"{where}: not UTF-8 text (byte {exc.start}): not a manifest") from None
        except (OSError, json.JSONDecodeError) as exc:
            raise StoreError(f"{where}: unreadable manifest ({exc})") from None
        if not isinstance(data, dict):
            raise StoreError(f"{where}: expected a JSON object, got {type(data).__name__}")
        version = data.get("schema_version")
        if not isinstance(version, int) or isinstance(version, bool) or version > MANIFEST_VERSION:
            raise StoreError(f"{where}: field 'schema_version' is {version!r}, expected an integer <= {MANIFEST_VERSION}")
        info = data.get("info", {})
        if not isinstance(info, dict):
            raise StoreError(f"{where}: field 'info' must be an object, got {type(info).__name__}")
        sequences = data.get("sequences")
        if not isinstance(sequences, list):
            raise StoreError(f"{where}: field 'sequences' must be a list, got {type(sequences).__name__}")
        entries: dict[str, ManifestEntry] = {}
        for i, e in enumerate(sequences):
            entry = _entry_from_json(e, f"{where}: field 'sequences[{i}]")
            if entry.name in entries:
                raise StoreError(f"{where}: field 'sequences[{i}].name': {entry.name!r} listed twice")
            entries[entry.name] = entry
        self.info = info
        self.entries = entries
        self._saved = text

    def _save(self) -> None:
        text = json.dumps(
            {
                "schema_version": MANIFEST_VERSION,
                "info": self.info,
                "sequences": [vars(e) for e in sorted(self.entries.values(), key=lambda e: e.name)],
            },
            indent=2, sort_keys=True, default=_json_default,
        ) + "\n"
        if text == getattr(self, "_saved", None) and self._manifest_path.is_file():
            return  # nothing changed: the manifest keeps its bytes and its mtime
        with atomic_path(self._manifest_path) as tmp:
            tmp.write_text(text, encoding="utf-8")
        self._saved = text

    # -- writing --
    def add(self, seq: ImuSequence, split: str) -> ManifestEntry:
        if split not in SPLITS:
            raise StoreError(f"{self.root}: split {split!r} for sequence {seq.name!r}; expected one of {SPLITS}")
        file = f"{SEQUENCE_DIR}/{seq.name}.h5"
        digest = write_sequence(self.root / file, seq)
        entry = ManifestEntry.of(seq, split, file, digest)
        self.entries[seq.name] = entry
        self._save()
        return entry

    def remove(self, name: str) -> None:
        """Drop ``name`` from the manifest, then delete its file (if any)."""
        path = self.path_of(name)
        del self.entries[name]
        self._save()
        path.unlink(missing_ok=True)

    def set_info(self, **info) -> None:
        self.info.update(info)
        self._save()

    # -- integrity --
    def check(self, name: str) -> FileProblem | None:
        """None when ``name``'s file matches its entry (size, then sha256), else the problem."""
        e = self.entries[name]
        path = self.root / e.file
        if not path.is_file():
            return FileProblem(name, e.file, MISSING, f"{path}: file missing")
        if e.sha256 is None:  # written before checksums: it must at least open
            try:
                with h5py.File(path, "r"):
                    pass
            except OSError:
                return FileProblem(name, e.file, DAMAGED, f"{path}: not a readable HDF5 file (no checksum recorded)")
            return None
        size = path.stat().st_size
        if e.size is not None and size != e.size:
            return FileProblem(name, e.file, DAMAGED, f"{path}: {size} bytes, the manifest's field 'size' says {e.size}")
        if file_digest(path)[1] != e.sha256:
            return FileProblem(name, e.file, DAMAGED, f"{path}: content differs from the manifest's field 'sha256'")
        return None

    def verify(self) -> list[FileProblem]:
        """Every entry whose file is missing or damaged, by name."""
        return [p for n in self.names() if (p := self.check(n)) is not None]

    # -- reading --
    def __contains__(self, name: str) -> bool:
        return name in self.entries and (self.root / self.entries[name].file).is_file()

    def __len__(self) -> int:
        return len(self.entries)

    def names(self, split: str | None = None, platform: str | None = None) -> list[str]:
        return sorted(
            e.name
            for e in self.entries.values()
            if (split is None or e.split == split) and (platform is None or e.platform == platform)
        )

    def path_of(self, name: str) -> Path:
        if name not in self.entries:
            raise StoreError(f"{self.root}: no sequence named {name!r}")
        return self.root / self.entries[name].file

    def load(self, name: str) -> ImuSequence:
        return read_sequence(self.path_of(name))

    def __iter__(self) -> Iterator[ImuSequence]:
        for name in self.names():
            yield self.load(name)

    def summary(self) -> dict[str, Any]:
        """Counts and hours per platform and split, for ``data info``."""
        out: dict[str, Any] = {"sequences": len(self.entries), "hours": 0.0, "by_platform": {}, "by_split": {}}
        for e in self.entries.values():
            out["hours"] += e.duration_s / 3600.0
            for key, group in (("by_platform", e.platform), ("by_split", e.split)):
                slot = out[key].setdefault(group, {"sequences": 0, "hours": 0.0})
                slot["sequences"] += 1
                slot["hours"] += e.duration_s / 3600.0
        return out


def _entry_from_json(e, where: str) -> ManifestEntry:
    """One manifest entry, every field type-checked (a hand-edited or foreign manifest fails here)."""
    if not isinstance(e, dict):
        raise StoreError(f"{where}' must be an object, got {type(e).__name__}")
    unknown = sorted(set(e) - set(_ENTRY_TYPES))
    if unknown:
        raise StoreError(f"{where}': unknown field(s) {', '.join(unknown)}")
    for key in _REQUIRED_ENTRY_FIELDS:
        if key not in e:
            raise StoreError(f"{where}.{key}' missing")
    for key, value in e.items():
        types, expected = _ENTRY_TYPES[key]
        if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
            raise StoreError(f"{where}.{key}' must be {expected}, got {value!r}")
    file = Path(e["file"])
    if file.is_absolute() or ".." in file.parts or not e["file"]:
        raise StoreError(f"{where}.file' is {e['file']!r}: expected a path inside the store")
    if e["split"] not in SPLITS:
        raise StoreError(f"{where}.split' is {e['split']!r}, expected one of {', '.join(SPLITS)}")
    return ManifestEntry(**e)
