"""ROS bags: ROS 1 ``.bag`` files and ROS 2 bags (sqlite3 ``.db3`` or ``.mcap`` storage), read and
written with the pure-Python ``rosbags`` library (its ``AnyReader`` opens all three).

Units, one sequence each: a ``.bag`` file, a ROS 2 bag folder (``metadata.yaml`` beside its
storage files) or a bare ``.db3`` / ``.mcap`` file. A dataset root is a folder of such units;
anything else in it is set aside as not a recording, and a unit that cannot be opened or read
(a truncated or non-bag file named ``*.bag``) fails on its own (``reading.read_dataset``). A
recording split over several ROS 1 files (GrandTour ships one ``.bag`` per sensor group) is not
merged: each file is its own unit, so the IMU and its ground truth must share a bag.

Topics (reader options, ``--option KEY=VALUE`` of ``data info`` / ``data convert``):

* ``imu_topic``: the ``sensor_msgs/msg/Imu`` stream; default: the only Imu topic of the bag.
* ``gt_topic``: the ground truth, a ``nav_msgs/msg/Odometry``, ``geometry_msgs/msg/PoseStamped``
  or ``tf2_msgs/msg/TFMessage`` topic (``/tf``), or ``none``. Default: among the Odometry and
  PoseStamped topics, the one whose name says ground truth (:data:`GT_HINTS`: ``ground_truth``,
  ``gt``, ``mocap``, ``vicon``, ``tc_odometry`` ...); a lone candidate with a plain name (``/odom``)
  is taken with a note; no candidate means no ground truth (or ``/tf`` when ``child_frame`` is
  given). Several candidates with nothing to choose between them are an error that lists them.
* ``gt_frame`` / ``child_frame``: the parent (world) and tracked frame of a ``/tf`` ground truth
  (``child_frame`` defaults to the IMU's ``header.frame_id`` when ``/tf`` carries it, ``gt_frame`` to
  the only parent of the child). ``child_frame`` also overrides the tracked frame of an Odometry
  (its ``child_frame_id``) or PoseStamped (which names none: taken as the IMU frame, noted).
* ``body_topic``: an Odometry/PoseStamped topic read as the odometry target ``body_p``/``body_q``
  (pedestrians); default: :data:`EXPORT_BODY_TOPIC` when present; ``none`` disables.
* ``platform``: the label of every sequence; default: what a bag written by :func:`write` says in
  its ``custom_data``, else :data:`DEFAULT_PLATFORM` (GrandTour and Go2 logs are robots).

Conventions applied: ROS quaternions are (x, y, z, w) and become (w, x, y, z); ROS IMU messages
already hold rad/s and specific force in m/s^2 (checked against gravity); poses are
world-from-frame. Times come from ``header.stamp`` (a stream with zero stamps falls back to the
bag's receive time, noted), sorted, exact duplicates dropped (noted), and are kept as
``t = (stamp_ns - t0_ns) / 1e9`` with the first IMU stamp ``meta["t0_ns"]`` so nothing is lost to
float64. Ground truth shares the clock.

Extrinsics: when the ground truth tracks a frame other than the IMU's ``header.frame_id`` and the
``/tf_static`` tree links them (a chain of static transforms, in either direction), the fixed
``T_child_imu`` is applied so that the ground truth is the IMU's pose: ``p_imu = p + R t``,
``q_imu = q * q_ext`` (:func:`~._common.carry_pose`); ``meta["ground_truth_extrinsic"]`` says what
was applied. Without such a chain the ground truth is kept as is and a note says so.

Gaps: dropped messages are reported in ``meta["gaps"]`` (steps over 5x the median step, the
project's rule) and never rejected at read time (like the other readers). ``data convert``'s
resampling interpolates the IMU across a hole; so that nothing trains or scores on that, ground
truth is marked invalid at the two samples that bracket each IMU gap (the resampled hole is then
invalid and no window spans it), with a note. Ground truth is interpolated onto IMU time only
across its own steps up to 5x its median step (:data:`GT_GAP_FACTOR`), NaN and invalid beyond.
Velocity: central differences of the ground-truth positions per stretch of tracking (an Odometry
twist is not trusted: publishers disagree on its frame).

Export (:func:`write`, ``data export --to rosbag [--option storage=sqlite3]``): one ROS 2 bag
(version 9, mcap by default) per sequence, ``OUT/<name>/``, with :data:`EXPORT_IMU_TOPIC`
(``sensor_msgs/msg/Imu``, frame :data:`EXPORT_IMU_FRAME`), :data:`EXPORT_GT_TOPIC` (Odometry
:data:`EXPORT_WORLD_FRAME` -> ``imu_link``) and, when the sequence has a body pose,
:data:`EXPORT_BODY_TOPIC` (Odometry world -> :data:`EXPORT_BODY_FRAME`). Stamps are
``t0_ns + round((t - t[0]) * 1e9)`` (``t0_ns`` from meta, else :data:`DEFAULT_T0_NS`). Reading
an export gives the same samples: times relative to the first sample to the nanosecond, IMU and
positions bit for bit, quaternions to 1e-12 up to sign (renormalised; slerp gives w >= 0), platform and name as written;
``gt_v`` is re-derived from positions, not copied; only valid poses are written, so an invalid
ground-truth stretch shorter than 5 samples reads back as interpolated, and the first pose after a
longer one reads back invalid (``resample_ground_truth`` brackets a sample lying exactly on a pose
with the pose before it, here the hole).
"""

from __future__ import annotations

import json
import os
import re
from collections import deque
from pathlib import Path

import numpy as np

from ... import frames
from ...errors import ConfigError, DataFormatError, SequenceError
from ..sequence import ImuSequence, ValidationLimits, resample_ground_truth, validate
from ._common import (
    atomic_dir,
    carry_pose,
    check_finite,
    check_gravity_units,
    check_unit_quaternions,
    gaps_of,
    velocity_per_stretch,
)
from ._common import sequence_name as _safe_name
from .reading import NOT_A_RECORDING, Skipped, Survey

NAME = "rosbag"
BAG_SUFFIXES = (".bag", ".db3", ".mcap")
ROS2_METADATA = "metadata.yaml"

IMU_TYPE = "sensor_msgs/msg/Imu"
ODOM_TYPE = "nav_msgs/msg/Odometry"
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
TF_TYPE = "tf2_msgs/msg/TFMessage"
POSE_TYPES = (ODOM_TYPE, POSE_TYPE)
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"

GT_HINTS = ("ground_truth", "groundtruth", "ground-truth", "gt", "mocap", "vicon", "optitrack", "qualisys", "leica",
            "tc_odometry", "reference")
"""Words (between ``/``, ``_``, ``-`` or as these substrings) that mark a topic as ground truth."""

DEFAULT_PLATFORM = "quadruped"
GT_GAP_FACTOR = 5.0
READ_LIMITS = ValidationLimits(max_gap_s=float("inf"))
"""Gaps are reported in meta at read time, not rejected (convert resamples across them)."""

EXPORT_IMU_TOPIC = "/imu"
EXPORT_GT_TOPIC = "/odometry/ground_truth"
EXPORT_BODY_TOPIC = "/odometry/body"
EXPORT_IMU_FRAME = "imu_link"
EXPORT_WORLD_FRAME = "world"
EXPORT_BODY_FRAME = "body"
EXPORT_STORAGES = ("mcap", "sqlite3")
DEFAULT_T0_NS = 1_000_000_000
"""First stamp of an export whose sequence carries no ``t0_ns`` (1 s: a zero stamp means unstamped)."""
CUSTOM_PREFIX = "xionet_sim."


# ---- layout --------------------------------------------------------------------------------

def is_bag(path) -> bool:
    """A ``.bag`` / ``.db3`` / ``.mcap`` file or a ROS 2 bag folder (``metadata.yaml`` inside)."""
    path = Path(path)
    if path.is_dir():
        return (path / ROS2_METADATA).is_file()
    return path.is_file() and path.suffix.lower() in BAG_SUFFIXES


def detect(path) -> bool:
    path = Path(path)
    if is_bag(path):
        return True
    return path.is_dir() and any(is_bag(p) for p in path.iterdir() if not p.name.startswith("."))


def _check_options(platform, gt_topic, imu_topic, body_topic, gt_frame, child_frame) -> None:
    if platform is not None and (not isinstance(platform, str) or not platform):
        raise ConfigError(f"option platform={platform!r}: expected a platform label such as 'pedestrian' or 'quadruped'")
    for key, value in (("gt_topic", gt_topic), ("imu_topic", imu_topic), ("body_topic", body_topic),
                       ("gt_frame", gt_frame), ("child_frame", child_frame)):
        if value is not None and (not isinstance(value, str) or not value):
            raise ConfigError(f"option {key}={value!r}: expected a topic or frame name")


def survey(path, platform=None, imu_topic=None, gt_topic=None, gt_frame=None, child_frame=None, body_topic=None,
           **options) -> Survey:
    """Bags under ``path`` (or ``path`` itself); other files and folders set aside."""
    _check_options(platform, gt_topic, imu_topic, body_topic, gt_frame, child_frame)
    path = Path(path)
    if is_bag(path):
        return Survey([path])
    if not path.is_dir():
        raise DataFormatError(path, None, "not a ROS bag: no such folder, and not a .bag, .db3 or .mcap file")
    units, skipped = [], []
    for p in sorted(p for p in path.iterdir() if not p.name.startswith(".")):
        if is_bag(p):
            units.append(p)
        else:
            skipped.append(Skipped(str(p), NOT_A_RECORDING, "not a ROS bag (.bag, .db3, .mcap, or a folder with "
                                                            f"{ROS2_METADATA})"))
    if not units:
        raise DataFormatError(path, None, f"no ROS bag found ({len(skipped)} item(s) set aside)")
    return Survey(units, skipped)


def sequences(path, **options) -> list[Path]:
    return survey(path, **options).units


def sequence_name(unit, **options) -> str:
    """The bag folder's name, or the bag file's name without its suffix."""
    unit = Path(os.path.abspath(unit))
    return _safe_name(unit if unit.is_dir() else unit.with_suffix(""))


def read(path, platform: str | None = None, imu_topic: str | None = None, gt_topic: str | None = None,
         gt_frame: str | None = None, child_frame: str | None = None, body_topic: str | None = None,
         **options) -> list[ImuSequence]:
    """Every bag under ``path`` (strict: the first that fails raises; see ``reading.read_dataset``)."""
    kw = {"platform": platform, "imu_topic": imu_topic, "gt_topic": gt_topic, "gt_frame": gt_frame,
          "child_frame": child_frame, "body_topic": body_topic}
    return [read_bag(u, **kw) for u in sequences(path, **kw)]


# ---- opening -------------------------------------------------------------------------------

class _Bag:
    """An open bag: topic -> message type, and messages of one topic as (receive_ns, msg)."""

    def __init__(self, path: Path):
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        self.path = path
        try:
            self.reader = AnyReader([path], default_typestore=get_typestore(Stores.LATEST))
            self.reader.open()
        except Exception as exc:  # noqa: BLE001 - rosbags, sqlite3, mcap and yaml raise unrelated types
            raise DataFormatError(path, None, f"not a readable ROS bag ({type(exc).__name__}: {exc})") from None
        self.topics = {name: info.msgtype for name, info in self.reader.topics.items()}
        self.kind = "ros2" if self.reader.is2 else "ros1"

    def iter(self, topic: str):
        """``(receive_ns, message)`` of ``topic``, deserialised one at a time."""
        conns = [c for c in self.reader.connections if c.topic == topic]
        try:
            for c, ts, raw in self.reader.messages(conns):
                yield int(ts), self.reader.deserialize(raw, c.msgtype)
        except Exception as exc:  # noqa: BLE001 - a truncated chunk or a bad message
            raise DataFormatError(self.path, topic, f"messages unreadable ({type(exc).__name__}: {exc})") from None

    def messages(self, topic: str) -> list:
        return list(self.iter(topic))

    def count(self, topic: str) -> int:
        return int(self.reader.topics[topic].msgcount)

    def custom_data(self) -> dict:
        out: dict = {}
        for r in self.reader.readers:
            custom = getattr(getattr(getattr(r, "storage", None), "metadata", None), "custom", None)
            if isinstance(custom, dict):
                out.update({str(k): str(v) for k, v in custom.items()})
        return out

    def storage(self) -> str:
        if self.kind == "ros1":
            return "ros1 bag"
        files = [self.path] if self.path.is_file() else list(self.path.iterdir())
        suffixes = {p.suffix.lower() for p in files} & {".db3", ".mcap"}
        return "ros2 " + "/".join(sorted("sqlite3" if s == ".db3" else "mcap" for s in suffixes))

    def close(self) -> None:
        self.reader.close()


# ---- topic choice --------------------------------------------------------------------------

def _suggests_ground_truth(topic: str) -> bool:
    low = topic.lower()
    words = set(re.split(r"[/_\-.]+", low))
    return any(h in words or (len(h) > 3 and h in low) for h in GT_HINTS)


def _listing(topics: dict[str, str], names) -> str:
    return ", ".join(f"{n} ({topics[n]})" for n in names)


def _choose_imu(bag: _Bag, imu_topic: str | None) -> str:
    imus = sorted(n for n, t in bag.topics.items() if t == IMU_TYPE)
    if imu_topic is not None:
        if bag.topics.get(imu_topic) != IMU_TYPE:
            raise DataFormatError(bag.path, "imu_topic", f"{imu_topic!r} is not a {IMU_TYPE} topic of this bag "
                                                         f"(Imu topics: {', '.join(imus) or 'none'})")
        return imu_topic
    if not imus:
        raise DataFormatError(bag.path, "imu_topic", f"no {IMU_TYPE} topic (topics: {_listing(bag.topics, sorted(bag.topics)) or 'none'})")
    if len(imus) > 1:
        raise DataFormatError(bag.path, "imu_topic", f"{len(imus)} {IMU_TYPE} topics: {', '.join(imus)}; "
                                                     "choose one with --option imu_topic=TOPIC")
    return imus[0]


def _choose_gt(bag: _Bag, gt_topic: str | None, child_frame: str | None, body_topic: str | None) -> str | None:
    """The ground-truth topic, or None; raises on an ambiguous choice."""
    if gt_topic == "none":
        return None
    allowed = (*POSE_TYPES, TF_TYPE)
    if gt_topic is not None:
        if bag.topics.get(gt_topic) not in allowed:
            have = sorted(n for n, t in bag.topics.items() if t in allowed)
            raise DataFormatError(bag.path, "gt_topic", f"{gt_topic!r} is not an Odometry, PoseStamped or TFMessage topic "
                                                        f"of this bag (candidates: {_listing(bag.topics, have) or 'none'})")
        return gt_topic
    cands = sorted(n for n, t in bag.topics.items() if t in POSE_TYPES and n != body_topic)
    hinted = [n for n in cands if _suggests_ground_truth(n)]
    if len(hinted) == 1:
        return hinted[0]
    if len(hinted) > 1 or len(cands) > 1:
        shown = hinted if len(hinted) > 1 else cands
        raise DataFormatError(bag.path, "gt_topic", f"ambiguous ground truth: {len(shown)} candidate topics "
                                                    f"{_listing(bag.topics, shown)}; choose one with --option "
                                                    "gt_topic=TOPIC (or gt_topic=none)")
    if cands:
        return cands[0]
    if child_frame is not None and bag.topics.get(TF_TOPIC) == TF_TYPE:
        return TF_TOPIC
    return None


# ---- streams -------------------------------------------------------------------------------

def _stamp_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _order(path: Path, topic: str, stamps: np.ndarray, recv: np.ndarray, notes: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """``(index, t_ns)``: messages sorted by header stamp (receive time when unstamped), duplicates dropped."""
    stamps = np.asarray(stamps, dtype=np.int64)
    if stamps.size and (stamps == 0).any():
        notes.append(f"{topic}: {int((stamps == 0).sum())} message(s) have a zero header.stamp; "
                     "the stream is timed by the bag's receive time")
        stamps = np.asarray(recv, dtype=np.int64)
    order = np.argsort(stamps, kind="stable")
    if np.any(order != np.arange(order.size)):
        notes.append(f"{topic}: messages recorded out of stamp order; sorted by stamp")
    t_ns = stamps[order]
    keep = np.concatenate([[True], np.diff(t_ns) > 0])
    if not keep.all():
        notes.append(f"{topic}: {int((~keep).sum())} message(s) with a duplicate stamp dropped")
    if keep.sum() < 2:
        raise DataFormatError(path, topic, f"has {int(keep.sum())} distinct stamp(s), expected at least 2")
    return order[keep], t_ns[keep]


def _xyz(v) -> list[float]:
    return [v.x, v.y, v.z]


def _wxyz(q) -> list[float]:
    return [q.w, q.x, q.y, q.z]


def _read_poses(bag: _Bag, topic: str, gt_frame: str | None, child_frame: str | None, imu_frame: str,
                notes: list[str]) -> dict:
    """``t_ns``, ``p``, ``q`` (w, x, y, z), ``parent``, ``child`` of one pose stream."""
    msgtype = bag.topics[topic]
    rows = []  # (recv, stamp, p, q)
    if msgtype == TF_TYPE:
        by_pair: dict[tuple[str, str], list] = {}
        for recv, m in bag.iter(topic):
            for tr in m.transforms:
                x = tr.transform
                by_pair.setdefault((tr.header.frame_id.lstrip("/"), tr.child_frame_id.lstrip("/")), []).append(
                    (recv, _stamp_ns(tr.header.stamp), _xyz(x.translation), _wxyz(x.rotation)))
        listing = ", ".join(f"{a}->{b}" for a, b in sorted(by_pair)) or "none"
        child = child_frame.lstrip("/") if child_frame else (imu_frame if any(b == imu_frame for _, b in by_pair) else None)
        if child is None:
            raise DataFormatError(bag.path, "child_frame", f"{topic}: which frame is the ground truth? pairs: {listing}; "
                                                           "set --option child_frame=FRAME (and gt_frame=PARENT)")
        parents = sorted({a for a, b in by_pair if b == child})
        parent = gt_frame.lstrip("/") if gt_frame else (parents[0] if len(parents) == 1 else None)
        if parent is None or (parent, child) not in by_pair:
            raise DataFormatError(bag.path, "gt_frame", f"{topic}: no unique transform parent->{child} "
                                                        f"(pairs: {listing}); set --option gt_frame=PARENT")
        rows = by_pair[(parent, child)]
    else:
        parent = child = None
        for recv, m in bag.iter(topic):
            pose = m.pose.pose if msgtype == ODOM_TYPE else m.pose
            rows.append((recv, _stamp_ns(m.header.stamp), _xyz(pose.position), _wxyz(pose.orientation)))
            parent = parent or m.header.frame_id.lstrip("/")
            if msgtype == ODOM_TYPE:
                child = child or m.child_frame_id.lstrip("/")
        if child_frame:
            if child and child != child_frame.lstrip("/"):
                notes.append(f"{topic}: child_frame_id {child!r} overridden by option child_frame={child_frame}")
            child = child_frame.lstrip("/")
        elif not child:
            child = imu_frame
            notes.append(f"{topic}: {msgtype} names no child frame; taken as the pose of the IMU frame "
                         f"{imu_frame!r} (set --option child_frame=FRAME otherwise)")
    if len(rows) < 2:
        raise DataFormatError(bag.path, topic, f"has {len(rows)} pose(s), expected at least 2")
    recv = np.array([r[0] for r in rows], dtype=np.int64)
    stamps = np.array([r[1] for r in rows], dtype=np.int64)
    idx, t_ns = _order(bag.path, topic, stamps, recv, notes)
    p = np.array([r[2] for r in rows], dtype=np.float64)[idx]
    q = np.array([r[3] for r in rows], dtype=np.float64)[idx]
    ok = np.isfinite(q).all(axis=1) & np.isfinite(p).all(axis=1)
    check_unit_quaternions(bag.path, f"{topic}.orientation", q[ok])
    q[ok] = frames.normalize(q[ok])
    q[~ok] = np.nan
    p[~ok] = np.nan
    return {"t_ns": t_ns, "p": p, "q": q, "parent": parent, "child": child}


def _static_transform(bag: _Bag, src: str, dst: str) -> np.ndarray | None:
    """``T_src_dst`` (4x4, dst in src) through the static tf tree (either direction), or None."""
    edges: dict[str, list[tuple[str, np.ndarray]]] = {}
    for topic, msgtype in bag.topics.items():
        if msgtype != TF_TYPE or not topic.rstrip("/").endswith("tf_static"):
            continue
        for _, m in bag.iter(topic):
            for tr in m.transforms:
                a, b = tr.header.frame_id.lstrip("/"), tr.child_frame_id.lstrip("/")
                T = np.eye(4)
                T[:3, :3] = frames.quat_to_rotmat(frames.normalize(np.array(_wxyz(tr.transform.rotation))))
                T[:3, 3] = _xyz(tr.transform.translation)
                edges.setdefault(a, []).append((b, T))
                edges.setdefault(b, []).append((a, np.linalg.inv(T)))
    seen = {src: np.eye(4)}
    todo = deque([src])
    while todo:
        cur = todo.popleft()
        if cur == dst:
            return seen[cur]
        for nxt, T in edges.get(cur, []):
            if nxt not in seen:
                seen[nxt] = seen[cur] @ T
                todo.append(nxt)
    return None


# ---- one bag -------------------------------------------------------------------------------

def read_bag(unit, platform: str | None = None, imu_topic: str | None = None, gt_topic: str | None = None,
             gt_frame: str | None = None, child_frame: str | None = None, body_topic: str | None = None) -> ImuSequence:
    unit = Path(unit)
    _check_options(platform, gt_topic, imu_topic, body_topic, gt_frame, child_frame)
    bag = _Bag(unit)
    try:
        return _read_open(bag, platform, imu_topic, gt_topic, gt_frame, child_frame, body_topic)
    finally:
        bag.close()


def _read_open(bag: _Bag, platform, imu_topic, gt_topic, gt_frame, child_frame, body_topic) -> ImuSequence:
    unit = bag.path
    notes: list[str] = []
    imu_topic = _choose_imu(bag, imu_topic)
    if body_topic is None:
        body_topic = EXPORT_BODY_TOPIC if bag.topics.get(EXPORT_BODY_TOPIC) in POSE_TYPES else "none"
    elif body_topic != "none" and bag.topics.get(body_topic) not in POSE_TYPES:
        raise DataFormatError(unit, "body_topic", f"{body_topic!r} is not an Odometry or PoseStamped topic of this bag")
    gt_topic = _choose_gt(bag, gt_topic, child_frame, body_topic)

    # one row per message, filled while streaming (a long bag holds millions of messages)
    n_max = bag.count(imu_topic)
    stamps, recv = np.zeros(n_max, dtype=np.int64), np.zeros(n_max, dtype=np.int64)
    values = np.empty((n_max, 11))  # gyro 3, accel 3, orientation w x y z, orientation_covariance[0]
    frame_ids: dict[str, int] = {}
    n = 0
    for n, (ns, m) in enumerate(bag.iter(imu_topic), start=1):
        recv[n - 1], stamps[n - 1] = ns, _stamp_ns(m.header.stamp)
        values[n - 1] = (*_xyz(m.angular_velocity), *_xyz(m.linear_acceleration), *_wxyz(m.orientation),
                         m.orientation_covariance[0])
        frame = m.header.frame_id.lstrip("/")
        frame_ids[frame] = frame_ids.get(frame, 0) + 1
    if n < 2:
        raise DataFormatError(unit, imu_topic, f"has {n} message(s), expected at least 2")
    idx, t_ns = _order(unit, imu_topic, stamps[:n], recv[:n], notes)
    values = values[idx]
    gyro, accel, q_dev = values[:, 0:3], values[:, 3:6], values[:, 6:10]
    check_finite(unit, f"{imu_topic}.angular_velocity", gyro)
    check_finite(unit, f"{imu_topic}.linear_acceleration", accel)
    imu_frame = max(frame_ids, key=frame_ids.get)
    t0_ns = int(t_ns[0])
    t = (t_ns - t0_ns).astype(np.float64) / 1e9
    check_gravity_units(unit, f"{imu_topic}.linear_acceleration", t, accel, gyro)
    device_q = None
    if (values[:, 10] != -1.0).all() and np.isfinite(q_dev).all() and np.allclose(np.linalg.norm(q_dev, axis=1), 1.0, atol=1e-2):
        device_q = frames.normalize(q_dev)

    custom = bag.custom_data()
    platform_source = "option platform"
    if platform is None:
        platform = custom.get(CUSTOM_PREFIX + "platform") or DEFAULT_PLATFORM
        platform_source = "bag custom_data" if CUSTOM_PREFIX + "platform" in custom else "default (ROS bags are robot logs)"
    meta: dict = {
        "dataset": "rosbag", "bag_storage": bag.storage(), "imu_topic": imu_topic, "imu_frame": imu_frame,
        "device": custom.get(CUSTOM_PREFIX + "device") or imu_topic,
        "native_rate_hz": round(float(1.0 / np.median(np.diff(t))), 3), "t0_ns": t0_ns,
        "time_origin": "first IMU header.stamp (t0_ns); ground truth on the same clock",
        "platform_source": platform_source, "ground_truth": None,
    }
    if len(frame_ids) > 1:
        notes.append(f"{imu_topic}: several header.frame_id values; the most common, {imu_frame!r}, is used")
    if custom.get(CUSTOM_PREFIX + "split"):
        meta["split"] = custom[CUSTOM_PREFIX + "split"]
    gaps = gaps_of(t, imu_topic)

    kw: dict = {}
    if gt_topic is not None:
        gt, gt_meta, t_gt = _ground_truth(bag, gt_topic, gt_frame, child_frame, imu_frame, t0_ns, t, notes)
        gaps += gaps_of(t_gt, gt_topic)
        meta.update(gt_meta)
        kw.update(gt)
    else:
        notes.append("no ground truth topic (Odometry, PoseStamped, or /tf with child_frame=)")
    if body_topic != "none":
        body, _, _ = _ground_truth(bag, body_topic, None, None, EXPORT_BODY_FRAME, t0_ns, t, notes, carry=False)
        kw["body_p"], kw["body_q"] = body["gt_p"], body["gt_q"]
        kw["gt_valid"] = body["gt_valid"] & kw["gt_valid"] if "gt_valid" in kw else body["gt_valid"]
        meta["body_topic"] = body_topic
    imu_gaps = [g for g in gaps if g["sensor"] == imu_topic]
    if imu_gaps:
        longest = max(imu_gaps, key=lambda g: g["length_s"])
        edges = np.flatnonzero(np.diff(t) > GT_GAP_FACTOR * float(np.median(np.diff(t))))
        text = (f"{imu_topic}: {len(imu_gaps)} gap(s) of dropped messages (longest {longest['length_s']:.3f} s at "
                f"{longest['start_s']:.3f} s); resampling interpolates the IMU across them")
        if "gt_valid" in kw:
            kw["gt_valid"] = kw["gt_valid"].copy()
            kw["gt_valid"][np.concatenate([edges, edges + 1])] = False
            for key in ("gt_p", "gt_q", "gt_v", "body_p", "body_q"):
                if kw.get(key) is not None:
                    kw[key][~kw["gt_valid"]] = np.nan
            text += ", so ground truth is marked invalid at their edges and no window spans them"
        notes.append(text)
    if "gt_valid" in kw:
        meta["gt_valid_fraction"] = round(float(kw["gt_valid"].mean()), 4)
    meta["gaps"] = gaps
    meta["notes"] = notes
    seq = ImuSequence(
        name=sequence_name(unit), t=t, gyro=gyro, accel=accel, platform=platform, device_q=device_q, meta=meta,
        source={"dataset": "rosbag", "format": NAME, "path": str(unit), "imu_topic": imu_topic}, **kw,
    )
    return validate(seq, where=f"{unit}:{imu_topic}", limits=READ_LIMITS)


def _ground_truth(bag: _Bag, topic: str, gt_frame, child_frame, imu_frame: str, t0_ns: int, t: np.ndarray,
                  notes: list[str], carry: bool = True) -> tuple[dict, dict, np.ndarray]:
    """Ground truth of ``topic`` carried to the IMU frame and sampled on IMU time."""
    poses = _read_poses(bag, topic, gt_frame, child_frame, imu_frame, notes)
    t_gt = (poses["t_ns"] - t0_ns).astype(np.float64) / 1e9
    p, q = poses["p"], poses["q"]
    extrinsic: dict = {"ground_truth_frame": poses["child"], "imu_frame": imu_frame}
    if carry and poses["child"] != imu_frame:
        T = _static_transform(bag, poses["child"], imu_frame) if imu_frame else None
        if T is None:
            extrinsic["applied"] = "none: no /tf_static chain between the frames"
            notes.append(f"{topic} tracks frame {poses['child']!r} but the IMU is {imu_frame!r} and no /tf_static "
                         "transform links them: ground truth kept as the pose of that frame, not of the IMU")
        else:
            p, q = carry_pose(p, q, T)
            extrinsic["applied"] = f"T_{poses['child']}_{imu_frame} from /tf_static: p + R t, q * q_ext"
            extrinsic["T_child_imu"] = np.round(T, 12).tolist()
    elif carry:
        extrinsic["applied"] = "none needed (same frame)"
    max_gap = GT_GAP_FACTOR * float(np.median(np.diff(t_gt)))
    v = velocity_per_stretch(t_gt, p, max_gap)
    ok = np.isfinite(p).all(axis=1) & np.isfinite(q).all(axis=1)
    try:
        gt = resample_ground_truth(t_gt, t, p=p, q=q, v=v if carry else None, valid=ok, max_gap_s=max_gap)
    except ValueError as exc:
        raise DataFormatError(bag.path, topic, f"unusable ground truth ({exc})") from None
    if not gt["gt_valid"].any():
        raise DataFormatError(bag.path, topic, f"stamps ({t_gt[0]:.3f}-{t_gt[-1]:.3f} s after t0_ns) do not overlap the "
                                               f"IMU (0-{t[-1]:.3f} s): different clocks?")
    meta = {"ground_truth": f"{topic} ({bag.topics[topic]}, {poses['parent']} -> {poses['child']})",
            "gt_topic": topic, "gt_world_frame": poses["parent"], "ground_truth_extrinsic": extrinsic,
            "gt_velocity": "central difference of ground-truth positions",
            "gt_orientation": "world-from-IMU (w, x, y, z)"}
    return gt, meta, t_gt


# ---- export --------------------------------------------------------------------------------

def write(seqs, out_dir, storage: str = "mcap", splits: dict | None = None) -> list[Path]:
    """One ROS 2 bag per sequence, ``out_dir/<name>/``, atomically (see the module docstring)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    if storage not in EXPORT_STORAGES:
        raise ConfigError(f"option storage={storage!r}: expected one of {', '.join(EXPORT_STORAGES)}")
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    ts = get_typestore(Stores.LATEST)
    out_dir = Path(out_dir)
    written = []
    with atomic_dir(out_dir) as tmp:
        for seq in seqs:
            validate(seq)
            for p_name, q_name in (("gt_p", "gt_q"), ("body_p", "body_q")):
                if getattr(seq, p_name) is not None and getattr(seq, q_name) is None:
                    raise SequenceError(seq.name, q_name, "an Odometry message needs an orientation with each position")
            with Writer(tmp / seq.name, version=9, storage_plugin=plugin) as w:
                _write_sequence(w, ts, seq, (splits or {}).get(seq.name))
            written.append(out_dir / seq.name)
    return written


def _write_sequence(w, ts, seq: ImuSequence, split: str | None) -> None:
    T = ts.types
    t0 = seq.meta.get("t0_ns")
    t0 = int(t0) if isinstance(t0, int) and t0 > 0 else DEFAULT_T0_NS
    stamps = t0 + np.round((np.asarray(seq.t, dtype=np.float64) - float(seq.t[0])) * 1e9).astype(np.int64)
    for key, value in {"name": seq.name, "platform": seq.platform, "split": split or seq.meta.get("split"),
                       "device": seq.meta.get("device"), "t0_ns": t0,
                       "source": json.dumps(seq.source, default=str)}.items():
        if value is not None:
            w.set_custom_data(CUSTOM_PREFIX + key, str(value))

    def header(ns: int, frame: str):
        return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=int(ns // 1_000_000_000),
                                                                               nanosec=int(ns % 1_000_000_000)),
                                        frame_id=frame)

    def vec(x):
        return T["geometry_msgs/msg/Vector3"](x=float(x[0]), y=float(x[1]), z=float(x[2]))

    def quat(q):
        return T["geometry_msgs/msg/Quaternion"](x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0]))

    zeros9 = np.zeros(9)
    no_orientation = np.zeros(9)
    no_orientation[0] = -1.0  # REP 145 / sensor_msgs/Imu: orientation not provided
    conn = w.add_connection(EXPORT_IMU_TOPIC, IMU_TYPE, typestore=ts)
    for k in range(len(seq)):
        has_q = seq.device_q is not None
        msg = T[IMU_TYPE](header=header(stamps[k], EXPORT_IMU_FRAME),
                          orientation=quat(seq.device_q[k] if has_q else (1.0, 0.0, 0.0, 0.0)),
                          orientation_covariance=zeros9 if has_q else no_orientation,
                          angular_velocity=vec(seq.gyro[k]), angular_velocity_covariance=zeros9,
                          linear_acceleration=vec(seq.accel[k]), linear_acceleration_covariance=zeros9)
        w.write(conn, int(stamps[k]), ts.serialize_cdr(msg, IMU_TYPE))
    for topic, child, p, q, v in ((EXPORT_GT_TOPIC, EXPORT_IMU_FRAME, seq.gt_p, seq.gt_q, seq.gt_v),
                                  (EXPORT_BODY_TOPIC, EXPORT_BODY_FRAME, seq.body_p, seq.body_q, None)):
        if p is None:
            continue
        ok = seq.valid & np.isfinite(p).all(axis=1) & np.isfinite(q).all(axis=1)
        # ROS: the twist is in the child frame
        v_child = None if v is None else frames.rotate(frames.quat_conjugate(np.where(ok[:, None], q, [1.0, 0, 0, 0])),
                                                       np.nan_to_num(v))
        conn = w.add_connection(topic, ODOM_TYPE, typestore=ts)
        cov = np.zeros(36)
        for k in np.flatnonzero(ok):
            pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=float(p[k, 0]), y=float(p[k, 1]),
                                                                                     z=float(p[k, 2])),
                                               orientation=quat(q[k]))
            twist = T["geometry_msgs/msg/Twist"](linear=vec(v_child[k] if v_child is not None else (0.0, 0.0, 0.0)),
                                                 angular=vec((0.0, 0.0, 0.0)))
            msg = T[ODOM_TYPE](header=header(stamps[k], EXPORT_WORLD_FRAME), child_frame_id=child,
                               pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov),
                               twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=cov))
            w.write(conn, int(stamps[k]), ts.serialize_cdr(msg, ODOM_TYPE))
