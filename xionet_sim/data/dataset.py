"""A torch ``Dataset`` of network-frame windows served lazily from a :class:`DatasetStore`.

Construction reads, per sequence, only what decides where windows may start (timestamps,
ground-truth validity, the target positions and the attitude quaternions) and keeps a flat
index of ``(sequence, start)`` pairs. An item reads its own slices from the sequence's file;
at most ``cache_sequences`` files are open at a time (least recently used closed first), so
memory does not grow with the dataset. Files are opened lazily in the process that reads
them, which makes the dataset safe under ``DataLoader(num_workers > 0)``.

The store writes contiguous, uncompressed HDF5 datasets; for those the index records each
array's byte offset and an item reads it through a read-only ``np.memmap`` of the file
(a slice costs microseconds, against tens for an h5py read; pages are the OS's cache, not
ours). Chunked or compressed files, written by other tools, are read through h5py.

Augmentation is a pure function of ``(seed, epoch, item)``: the same item in the same epoch
gets the same perturbation whatever the worker count or the order of reading.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import torch
from torch.utils.data import Dataset

from .. import frames
from ..errors import SequenceError, StoreError
from .store import SPLITS, DatasetStore
from .windows import (
    ATTITUDE_SOURCES,
    WindowSpec,
    check_rate,
    displacement_in_frame,
    network_frame,
    quats_to_rotmats,
    usable_samples,
    valid_starts,
)

DEFAULT_SPEC = WindowSpec()
"""1 s windows at 200 Hz, stride 10 (the training default)."""


@dataclass(frozen=True)
class Augment:
    """The field's usual window augmentations; all off by default.

    Attributes:
        random_yaw: rotate the input (gyro and accel) and the target together about world z
            by a uniform random angle in [0, 2 pi). The network frame removes heading only up
            to the first sample's yaw estimate; this teaches the rest of the invariance.
        gyro_bias_sigma: standard deviation (rad/s) of a constant gyro bias per window,
            one draw per axis.
        accel_bias_sigma: standard deviation (m/s^2) of a constant accelerometer bias per
            window, one draw per axis.
            Biases are added in the SENSOR frame before rotation, because that is where a
            real IMU's bias is constant (and where the EKF models it): for a swinging phone it
            reaches the network frame rotated by the attitude, i.e. time-varying.
        gravity_tilt_deg: largest angle (deg) of a rotation about a random horizontal axis
            applied to the whole input (gyro and accel, target unchanged), simulating an
            attitude estimate whose gravity direction is off. The angle is uniform in
            [0, gravity_tilt_deg], as TLIO's gravity perturbation.
        random_yaw_platforms: the platforms whose windows get the random yaw (empty: every
            platform, the suites' setting). A robot's IMU is bolted to its trunk, so the network
            frame already holds the direction of motion and the yaw hides it; a phone's heading
            changes with the grip, and the yaw teaches a pedestrian network to read the
            direction from the motion. On the quick suite (500 steps, 3 training seeds) the Go2
            expert's test-window error fell without it (0.120 -> 0.104 m) but its sim-go2 ATE
            rose (1.78 +- 0.22 -> 2.27 +- 0.25 m), while RoNIN-ResNet's and TLIO's fell (5.81 ->
            3.30, 7.50 -> 4.09 m) and TLIO's sim-pedestrian rose (24.3 -> 36.5 m): a window
            error that drops is not an ATE that drops (a direction bias that the yaw averages
            out integrates into the path). Pedestrians without it: 0.54 -> 0.72 m per window.
    """

    random_yaw: bool = False
    gyro_bias_sigma: float = 0.0
    accel_bias_sigma: float = 0.0
    gravity_tilt_deg: float = 0.0
    random_yaw_platforms: tuple[str, ...] = ()

    def yaw_for(self, platform: str) -> bool:
        """Whether windows of ``platform`` get the random yaw."""
        return self.random_yaw and (not self.random_yaw_platforms or platform in self.random_yaw_platforms)

    @property
    def active(self) -> bool:
        return bool(self.random_yaw or self.gyro_bias_sigma > 0 or self.accel_bias_sigma > 0 or self.gravity_tilt_deg > 0)


@dataclass(frozen=True)
class _Draw:
    """One item's random numbers, drawn in a fixed order so that turning one augmentation
    on or off does not change the others' draws."""

    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    tilt_axis_angle: float
    tilt_fraction: float
    yaw: float

    @classmethod
    def of(cls, seed: int, epoch: int, item: int) -> _Draw:
        rng = np.random.default_rng([int(seed), int(epoch), int(item)])
        return cls(
            gyro_bias=rng.standard_normal(3),
            accel_bias=rng.standard_normal(3),
            tilt_axis_angle=float(rng.uniform(0.0, 2.0 * np.pi)),
            tilt_fraction=float(rng.uniform(0.0, 1.0)),
            yaw=float(rng.uniform(0.0, 2.0 * np.pi)),
        )


def augmentation_rotation(aug: Augment, draw: _Draw, yaw: bool) -> np.ndarray:
    """The rotation applied to a network-frame window: the random yaw (``yaw``: whether this
    window gets it, :meth:`Augment.yaw_for` its platform) after the gravity tilt."""
    R = np.eye(3)
    if aug.gravity_tilt_deg > 0:
        axis = np.array([np.cos(draw.tilt_axis_angle), np.sin(draw.tilt_axis_angle), 0.0])
        R = frames.so3_exp(np.deg2rad(aug.gravity_tilt_deg) * draw.tilt_fraction * axis)
    if yaw:
        R = frames.yaw_rotation(draw.yaw) @ R
    return R


def _rotate_channels(x: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Apply ``R`` to the gyro and the accel triplets of a (6, W) window."""
    return np.concatenate([R @ x[:3], R @ x[3:]], axis=0)


_ITEM_FIELDS = ("gyro", "accel", "target", "attitude")
"""The arrays an item reads: sensor-frame IMU, the target positions, the attitude."""


@dataclass(frozen=True)
class _SequenceInfo:
    name: str
    path: Path
    platform: str
    fields: dict  # item field (_ITEM_FIELDS) -> the HDF5 dataset that holds it
    layout: dict | None  # item field -> (byte offset, dtype str, shape) when memory-mappable
    stamp: tuple  # (inode, size, mtime_ns) when indexed: offsets and starts are for this file


def _mappable(ds: h5py.Dataset) -> tuple[int, str, tuple] | None:
    """``(offset, dtype, shape)`` of a contiguous, unfiltered numeric dataset, else None."""
    if ds.chunks is not None or ds.compression is not None or ds.dtype.kind not in "fiu":
        return None
    offset = ds.id.get_offset()
    if offset is None:
        return None
    return int(offset), ds.dtype.str, tuple(ds.shape)


class WindowDataset(Dataset):
    """Network-frame windows of every sequence of a store split.

    Args:
        store: a :class:`DatasetStore` or the path of one.
        split: ``"train"``, ``"val"``, ``"test"`` or None for every split.
        spec: window length, stride and rate.
        platforms: the platform labels and their order (item ``"platform"`` indexes this
            tuple); sequences of other platforms are left out. None: the sorted platforms
            present in the selection.
        attitude: ``"gt"`` (ground truth ``gt_q``, for training) or ``"device"`` (``device_q``).
        augment: perturbations applied to each item (None: none).
        seed: augmentation seed; see :meth:`set_epoch`.
        names: restrict to these sequences (each must be in the store and the split).
        cache_sequences: most HDF5 files held open at a time per process.

    Items are dicts: ``x`` float32 [6, length], ``y`` float32 [3], ``platform`` int64,
    ``seq`` (index into :attr:`sequence_names`) and ``start`` (sample index).
    """

    def __init__(
        self,
        store: DatasetStore | str | os.PathLike,
        split: str | None = "train",
        spec: WindowSpec = DEFAULT_SPEC,
        platforms: tuple[str, ...] | None = None,
        attitude: str = "gt",
        augment: Augment | None = None,
        seed: int = 0,
        names: list[str] | None = None,
        cache_sequences: int = 8,
    ):
        if not isinstance(store, DatasetStore):
            store = DatasetStore(store)
        if split is not None and split not in SPLITS:
            raise StoreError(f"{store.root}: split {split!r}; expected one of {SPLITS} or None")
        if attitude not in ATTITUDE_SOURCES:
            raise StoreError(f"{store.root}: attitude source {attitude!r}; expected one of {sorted(ATTITUDE_SOURCES)}")
        if cache_sequences < 1:
            raise ValueError("cache_sequences must be >= 1")
        self.spec = spec
        self.attitude = attitude
        self.augment = augment if augment is not None and augment.active else None
        self.seed = int(seed)
        self.epoch = 0
        self.cache_sequences = int(cache_sequences)

        selected = store.names(split=split)
        if names is not None:
            unknown = sorted(set(names) - set(selected))
            if unknown:
                where = f"split {split!r}" if split else "the store"
                raise StoreError(f"{store.root}: sequence(s) {unknown} not in {where}")
            selected = sorted(set(names))
        if platforms is None:
            platforms = tuple(sorted({store.entries[n].platform for n in selected}))
        self.platforms = tuple(platforms)
        selected = [n for n in selected if store.entries[n].platform in self.platforms]
        if not selected:
            raise StoreError(f"{store.root}: no sequences in split {split!r} for platforms {self.platforms}")

        self._sequences: list[_SequenceInfo] = []
        seq_index, starts = [], []
        for name in selected:
            info, s = self._index_sequence(store, name)
            seq_index.append(np.full(s.size, len(self._sequences), dtype=np.int64))
            starts.append(s)
            self._sequences.append(info)
        self._seq = np.concatenate(seq_index)
        self._start = np.concatenate(starts)
        if self._seq.size == 0:
            raise StoreError(f"{store.root}: split {split!r} has no complete {spec.length}-sample window with valid ground truth")
        self._platform_of_seq = np.array([self.platforms.index(s.platform) for s in self._sequences], dtype=np.int64)
        self._open: OrderedDict[int, tuple[object, dict]] = OrderedDict()
        self._pid = os.getpid()

    def _index_sequence(self, store: DatasetStore, name: str) -> tuple[_SequenceInfo, np.ndarray]:
        """Read only the arrays that decide the valid starts of one sequence."""
        path = store.path_of(name)
        attitude_field = ATTITUDE_SOURCES[self.attitude]
        try:
            f = h5py.File(path, "r")
        except OSError as exc:
            raise StoreError(f"{path}: not a readable HDF5 file ({exc})") from None
        with f:
            for field in ("t", "gyro", "accel"):
                if field not in f:
                    raise SequenceError(path, field, "missing")
            target_field = "body_p" if "body_p" in f else "gt_p"
            if target_field not in f:
                raise SequenceError(path, "gt_p", "missing: windows need a target trajectory (gt_p or body_p)")
            if attitude_field not in f:
                raise SequenceError(path, attitude_field, f"missing: attitude source {self.attitude!r} needs it")
            t = f["t"][()]
            check_rate(t, self.spec, str(path))
            valid = f["gt_valid"][()] if "gt_valid" in f else np.ones(t.shape[0], dtype=bool)
            ok = usable_samples(valid, f[target_field][()], f[attitude_field][()])
            fields = dict(zip(_ITEM_FIELDS, ("gyro", "accel", target_field, attitude_field)))
            layout = {k: _mappable(f[v]) for k, v in fields.items()}
            if any(v is None for v in layout.values()):
                layout = None
        info = _SequenceInfo(name, path, store.entries[name].platform, fields, layout, _stamp(path))
        return info, valid_starts(t, ok, self.spec)

    # ---- public views ------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self._seq.size)

    @property
    def sequence_names(self) -> list[str]:
        return [s.name for s in self._sequences]

    @property
    def memory_mapped(self) -> list[bool]:
        """Per sequence: read through a memory map (True) or through h5py (False)."""
        return [s.layout is not None for s in self._sequences]

    @property
    def index(self) -> np.ndarray:
        """(M, 2) int64: ``(sequence, start)`` of every item."""
        return np.stack([self._seq, self._start], axis=1)

    @property
    def item_platforms(self) -> np.ndarray:
        """(M,) int64 platform index of every item (for balanced samplers)."""
        return self._platform_of_seq[self._seq]

    def window_counts_by_platform(self) -> dict[str, int]:
        counts = np.bincount(self.item_platforms, minlength=len(self.platforms))
        return {p: int(c) for p, c in zip(self.platforms, counts)}

    @property
    def open_sequences(self) -> int:
        """How many sequence files this process holds open now."""
        return len(self._open) if self._pid == os.getpid() else 0

    def set_epoch(self, epoch: int) -> None:
        """Select the augmentation draw of epoch ``epoch``. Call before creating the epoch's
        DataLoader iterator (workers receive a copy; persistent workers keep the old one)."""
        self.epoch = int(epoch)

    # ---- reading -----------------------------------------------------------------------
    def _arrays(self, s: int) -> dict:
        """The arrays of sequence ``s`` (memory maps or h5py datasets), from the
        per-process LRU of open files."""
        if self._pid != os.getpid():  # a forked worker: never touch the parent's handles
            self._open = OrderedDict()
            self._pid = os.getpid()
        if s in self._open:
            self._open.move_to_end(s)
            return self._open[s][1]
        while len(self._open) >= self.cache_sequences:
            _, (old, _) = self._open.popitem(last=False)
            _close(old)
        info = self._sequences[s]
        if _stamp(info.path) != info.stamp:
            raise StoreError(f"{info.path}: changed since the dataset was indexed; build a new WindowDataset")
        if info.layout is not None:
            handle = np.memmap(info.path, dtype=np.uint8, mode="r")
            arrays = {k: np.ndarray(shape, np.dtype(dt), buffer=handle, offset=off)
                      for k, (off, dt, shape) in info.layout.items()}
        else:
            handle = h5py.File(info.path, "r")
            arrays = {k: handle[v] for k, v in info.fields.items()}
        self._open[s] = (handle, arrays)
        return arrays

    def close(self) -> None:
        if self._pid == os.getpid():
            for handle, _ in self._open.values():
                _close(handle)
        self._open = OrderedDict()

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_open"] = OrderedDict()
        return state

    def __getitem__(self, k: int) -> dict:
        n = len(self)
        if not -n <= k < n:
            raise IndexError(f"item {k} out of range for {n} windows")
        k = int(k) % n
        s, i = int(self._seq[k]), int(self._start[k])
        w = int(self.spec.length)
        a = self._arrays(s)
        gyro = np.array(a["gyro"][i:i + w], dtype=float)  # copies: nothing keeps a map alive
        accel = np.array(a["accel"][i:i + w], dtype=float)
        R_ws = quats_to_rotmats(np.array(a["attitude"][i:i + w], dtype=float))
        p0, p1 = np.array(a["target"][i:i + w + 1:w], dtype=float)
        draw = _Draw.of(self.seed, self.epoch, k) if self.augment is not None else None
        if draw is not None:
            gyro = gyro + self.augment.gyro_bias_sigma * draw.gyro_bias
            accel = accel + self.augment.accel_bias_sigma * draw.accel_bias
        x, R_yaw = network_frame(gyro, accel, R_ws)
        y = displacement_in_frame(p0, p1, R_yaw)
        if draw is not None:
            yaw = self.augment.yaw_for(self._sequences[s].platform)
            R_aug = augmentation_rotation(self.augment, draw, yaw)
            x = _rotate_channels(x.astype(float), R_aug).astype(np.float32)
            if yaw:  # the tilt is an input error: the target stays
                y = frames.yaw_rotation(draw.yaw) @ y
        return {
            "x": torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32)),
            "y": torch.from_numpy(y.astype(np.float32)),
            "platform": torch.tensor(self._platform_of_seq[s], dtype=torch.int64),
            "seq": s,
            "start": i,
        }


def _stamp(path: Path) -> tuple:
    st = os.stat(path)
    return st.st_ino, st.st_size, st.st_mtime_ns


def _close(handle) -> None:
    """Close an h5py file; a memory map closes when its last view goes."""
    if isinstance(handle, h5py.File):
        handle.close()


class SequenceGroupSampler(torch.utils.data.Sampler):
    """A shuffling sampler that keeps reads inside ``group`` sequences at a time.

    Plain shuffling over more sequences than ``WindowDataset.cache_sequences`` reopens an
    HDF5 file for most items (several times slower: see benchmarks/bench_windows.py). This
    sampler shuffles the sequence order, cuts it into groups of ``group`` sequences (default:
    the dataset's cache size), and shuffles the windows within each group, so every item is
    still visited exactly once per epoch while at most ``group`` files are in use at a time.
    The order is a pure function of ``(seed, epoch)``; call :meth:`set_epoch` each epoch.
    Batches mix windows of ``group`` sequences rather than of the whole split.
    """

    def __init__(self, dataset: WindowDataset, group: int | None = None, seed: int = 0):
        self.dataset = dataset
        self.group = int(group or dataset.cache_sequences)
        if self.group < 1:
            raise ValueError("group must be >= 1")
        self.seed = int(seed)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.dataset)

    def __iter__(self):
        rng = np.random.default_rng([self.seed, self.epoch])
        seq = self.dataset.index[:, 0]
        order = rng.permutation(len(self.dataset.sequence_names))
        for g in range(0, order.size, self.group):
            items = np.flatnonzero(np.isin(seq, order[g:g + self.group]))
            yield from rng.permutation(items).tolist()
