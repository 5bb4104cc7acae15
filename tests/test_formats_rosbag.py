"""ROS bag reader and writer on bags written in the test with ``rosbags`` itself (its rosbag1 and
rosbag2 writers and typestore serialisation), never with the reader's own export code except in
the round-trip tests. Ground truth is a known trajectory (a level circle at constant yaw rate),
so poses, extrinsics and clocks are checked against closed forms rather than against the reader."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from xionet_sim import frames
from xionet_sim.cli import main
from xionet_sim.data import formats
from xionet_sim.data.formats import FAILED, NOT_A_RECORDING, detect_format, rosbag
from xionet_sim.data.sequence import ImuSequence, resample
from xionet_sim.data.store import DatasetStore
from xionet_sim.errors import DataFormatError, SequenceError

TS1 = get_typestore(Stores.ROS1_NOETIC)
TS2 = get_typestore(Stores.LATEST)
T0_NS = 1_700_000_000_123_456_789
"""Near today's epoch: float64 seconds would hold it only to ~256 ns."""
RATE, N = 200, 600  # 3 s at 200 Hz
RADIUS, YAW_RATE = 2.0, 0.5
EXT_T = np.array([0.10, -0.05, 0.20])  # imu_link in base_link
EXT_RX = np.pi / 2  # imu_link rotated 90 deg about base_link's x


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _q_of_rz(a):  # (w, x, y, z)
    return np.array([np.cos(a / 2), 0.0, 0.0, np.sin(a / 2)])


def _quat_to_R(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def body_pose(t):
    """base_link on a circle, heading along the velocity."""
    yaw = YAW_RATE * t
    p = np.stack([RADIUS * np.cos(yaw), RADIUS * np.sin(yaw), np.full_like(t, 0.5)], axis=1)
    return p, np.stack([_q_of_rz(y + np.pi / 2) for y in yaw])


# ---- bag construction with rosbags ----------------------------------------------------------

def _header(ts, ns, frame):
    H, Time = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    extra = {"seq": 0} if "seq" in H.__dataclass_fields__ else {}
    return H(**extra, stamp=Time(sec=int(ns // 10**9), nanosec=int(ns % 10**9)), frame_id=frame)


def _vec(ts, v):
    return ts.types["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _quat(ts, q):
    return ts.types["geometry_msgs/msg/Quaternion"](x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0]))


def imu_msg(ts, ns, k, frame="imu_link"):
    cov = np.zeros(9)
    cov[0] = -1.0
    return ts.types["sensor_msgs/msg/Imu"](
        header=_header(ts, ns, frame), orientation=_quat(ts, (1.0, 0, 0, 0)), orientation_covariance=cov,
        angular_velocity=_vec(ts, (0.001 * k, -0.02, YAW_RATE)), angular_velocity_covariance=np.zeros(9),
        linear_acceleration=_vec(ts, (0.1, -0.3 + 1e-4 * k, 9.81)), linear_acceleration_covariance=np.zeros(9))


def odom_msg(ts, ns, p, q, parent="world", child="imu_link"):
    T = ts.types
    pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]), orientation=_quat(ts, q))
    twist = T["geometry_msgs/msg/Twist"](linear=_vec(ts, (0, 0, 0)), angular=_vec(ts, (0, 0, 0)))
    return T["nav_msgs/msg/Odometry"](header=_header(ts, ns, parent), child_frame_id=child,
                                      pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                                      twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)))


def tf_msg(ts, ns, parent, child, t, q):
    T = ts.types
    tr = T["geometry_msgs/msg/Transform"](translation=_vec(ts, t), rotation=_quat(ts, q))
    stamped = T["geometry_msgs/msg/TransformStamped"](header=_header(ts, ns, parent), child_frame_id=child, transform=tr)
    return T["tf2_msgs/msg/TFMessage"](transforms=[stamped])


def write_bag(path: Path, kind: str, topics: dict[str, tuple[str, list]]) -> Path:
    """``topics``: name -> (msgtype, [(receive_ns, msg)]); ``kind``: ros1, sqlite3 or mcap."""
    if kind == "ros1":
        ts, writer = TS1, Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        ts, writer = TS2, Writer2(path, version=9, storage_plugin=plugin)
    ser = ts.serialize_ros1 if kind == "ros1" else ts.serialize_cdr
    with writer as w:
        for topic, (msgtype, msgs) in topics.items():
            conn = w.add_connection(topic, msgtype, typestore=ts)
            for ns, msg in msgs:
                w.write(conn, int(ns), ser(msg, msgtype))
    return path


def circle_bag(path: Path, kind: str, keep=None, gt_topic="/ground_truth/odometry", gt_child="imu_link",
               imu_frame="imu_link", static=False, zero_stamps=False, extra: dict | None = None) -> Path:
    """IMU at 200 Hz plus Odometry ground truth of ``gt_child`` at 200 Hz; optional /tf_static."""
    ts = TS1 if kind == "ros1" else TS2
    k_all = np.arange(N) if keep is None else np.asarray(keep)
    stamps = T0_NS + k_all * (10**9 // RATE)
    imu = [(ns + 700_000, imu_msg(ts, 0 if zero_stamps else ns, int(k), imu_frame)) for k, ns in zip(k_all, stamps)]
    t_gt = np.arange(N) / RATE
    p, q = body_pose(t_gt)
    gt = [(T0_NS + k * (10**9 // RATE) + 900_000, odom_msg(ts, T0_NS + k * (10**9 // RATE), p[k], q[k], child=gt_child))
          for k in range(N)]
    topics = {"/imu/data": ("sensor_msgs/msg/Imu", imu)}
    if gt_topic:
        topics[gt_topic] = ("nav_msgs/msg/Odometry", gt)
    if static:
        q_ext = np.array([np.cos(EXT_RX / 2), np.sin(EXT_RX / 2), 0.0, 0.0])
        topics["/tf_static"] = ("tf2_msgs/msg/TFMessage", [(T0_NS, tf_msg(ts, T0_NS, "base_link", "imu_link", EXT_T, q_ext))])
    topics.update(extra or {})
    suffix = {"ros1": ".bag", "sqlite3": "", "mcap": ""}[kind]
    return write_bag(path.with_name(path.name + suffix), kind, topics)


# ---- reading ---------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["ros1", "sqlite3", "mcap"])
def test_reads_ros1_and_ros2_bags_with_header_stamps_and_odometry_ground_truth(tmp_path, kind):
    bag = circle_bag(tmp_path / "run1", kind)
    assert detect_format(bag) == "rosbag" and detect_format(tmp_path) == "rosbag"
    (seq,) = rosbag.read(bag)
    assert seq.name == "run1" and seq.platform == "quadruped" and len(seq) == N
    assert seq.meta["t0_ns"] == T0_NS and seq.meta["imu_frame"] == "imu_link"
    assert seq.meta["gt_topic"] == "/ground_truth/odometry"
    # header stamps (not the receive time 0.7 ms later), relative to t0 to the nanosecond
    np.testing.assert_array_equal(seq.t, np.arange(N) * (10**9 // RATE) / 1e9)
    np.testing.assert_array_equal(seq.gyro[:, 0], 0.001 * np.arange(N))
    np.testing.assert_array_equal(seq.accel[:, 2], np.full(N, 9.81))
    assert seq.device_q is None  # orientation_covariance[0] == -1: no orientation
    p, q = body_pose(seq.t)
    assert seq.valid.all()
    np.testing.assert_allclose(seq.gt_p, p, atol=1e-12)
    np.testing.assert_allclose(np.abs(np.sum(seq.gt_q * q, axis=1)), 1.0, atol=1e-12)  # (w, x, y, z), sign-free
    speed = np.linalg.norm(seq.gt_v[5:-5], axis=1)
    np.testing.assert_allclose(speed, RADIUS * YAW_RATE, rtol=1e-4)
    assert seq.meta["gaps"] == [] and seq.meta["ground_truth_extrinsic"]["applied"] == "none needed (same frame)"


def test_zero_header_stamps_fall_back_to_receive_time_with_a_note(tmp_path):
    (seq,) = rosbag.read(circle_bag(tmp_path / "unstamped", "mcap", zero_stamps=True))
    assert seq.meta["t0_ns"] == T0_NS + 700_000
    assert any("zero header.stamp" in n and "receive time" in n for n in seq.meta["notes"])


def test_gap_of_dropped_imu_messages_is_noted_and_no_window_spans_it(tmp_path):
    keep = np.r_[0:200, 400:N]  # 1 s of IMU messages lost after t = 0.995 s
    (seq,) = rosbag.read(circle_bag(tmp_path / "gappy", "sqlite3", keep=keep))
    assert len(seq) == N - 200
    (gap,) = seq.meta["gaps"]
    assert gap["sensor"] == "/imu/data"
    assert gap["start_s"] == pytest.approx(0.995) and gap["length_s"] == pytest.approx(1.005)
    assert any("gap" in n and "/imu/data" in n for n in seq.meta["notes"])
    assert not seq.valid[199] and not seq.valid[200] and seq.valid[:199].all() and seq.valid[201:].all()
    out = resample(seq, 200.0)  # what data convert does: the IMU is interpolated across the hole...
    hole = (out.t > 0.995) & (out.t < 2.0)
    assert hole.sum() == 200 and not out.valid[hole].any()  # ...but its ground truth is invalid there


@pytest.mark.parametrize("source", ["odometry", "tf"])
def test_tf_static_extrinsic_carries_the_ground_truth_to_the_imu(tmp_path, source):
    ts = TS2
    if source == "odometry":
        bag = circle_bag(tmp_path / "ext", "mcap", gt_child="base_link", static=True)
        options = {}
    else:
        t_gt = np.arange(N) / RATE
        p, q = body_pose(t_gt)
        dyn = [(T0_NS + k * 5_000_000, tf_msg(ts, T0_NS + k * 5_000_000, "odom", "base_link", p[k], q[k])) for k in range(N)]
        bag = circle_bag(tmp_path / "ext", "mcap", gt_topic=None, static=True,
                         extra={"/tf": ("tf2_msgs/msg/TFMessage", dyn)})
        options = {"child_frame": "base_link"}
    (seq,) = rosbag.read(bag, **options)
    yaw = YAW_RATE * seq.t + np.pi / 2
    p_body = np.stack([RADIUS * np.cos(YAW_RATE * seq.t), RADIUS * np.sin(YAW_RATE * seq.t), np.full(N, 0.5)], axis=1)
    # closed form: p_imu = p_body + Rz(yaw) t, R_imu = Rz(yaw) Rx(90 deg)
    expected = p_body + np.stack([_rz(a) @ EXT_T for a in yaw])
    np.testing.assert_allclose(seq.gt_p, expected, atol=1e-9)
    for k in (0, 137, N - 1):
        np.testing.assert_allclose(_quat_to_R(seq.gt_q[k]), _rz(yaw[k]) @ _rx(EXT_RX), atol=1e-9)
    ext = seq.meta["ground_truth_extrinsic"]
    assert ext["ground_truth_frame"] == "base_link" and ext["imu_frame"] == "imu_link"
    assert "tf_static" in ext["applied"]


def test_without_tf_static_the_frame_mismatch_is_noted_not_guessed(tmp_path):
    (seq,) = rosbag.read(circle_bag(tmp_path / "noext", "mcap", gt_child="base_link"))
    np.testing.assert_allclose(seq.gt_p, body_pose(seq.t)[0], atol=1e-12)
    assert any("base_link" in n and "imu_link" in n and "tf_static" in n for n in seq.meta["notes"])


def test_ambiguous_topics_fail_naming_the_bag_and_the_option(tmp_path):
    ts = TS2
    two_imus = circle_bag(tmp_path / "two_imus", "mcap",
                          extra={"/imu/raw": ("sensor_msgs/msg/Imu", [(T0_NS + k * 5_000_000, imu_msg(ts, T0_NS + k * 5_000_000, k))
                                                                     for k in range(10)])})
    with pytest.raises(DataFormatError) as exc:
        rosbag.read(two_imus)
    msg = str(exc.value)
    assert str(two_imus) in msg and "imu_topic=" in msg and "/imu/data" in msg and "/imu/raw" in msg
    assert len(rosbag.read(two_imus, imu_topic="/imu/data")[0]) == N

    odom = [(T0_NS + k * 5_000_000, odom_msg(ts, T0_NS + k * 5_000_000, (0.0, 0.0, 0.0), (1.0, 0, 0, 0))) for k in range(N)]
    two_odoms = circle_bag(tmp_path / "two_odoms", "mcap", gt_topic="/odom",
                           extra={"/wheel/odom": ("nav_msgs/msg/Odometry", odom)})
    with pytest.raises(DataFormatError) as exc:
        rosbag.read(two_odoms)
    msg = str(exc.value)
    assert str(two_odoms) in msg and "gt_topic=" in msg and "/odom" in msg and "/wheel/odom" in msg
    # a name that says ground truth wins over plain odometry
    hinted = circle_bag(tmp_path / "hinted", "mcap", extra={"/wheel/odom": ("nav_msgs/msg/Odometry", odom)})
    assert rosbag.read(hinted)[0].meta["gt_topic"] == "/ground_truth/odometry"


def test_a_corrupt_bag_in_a_folder_is_skipped_and_reported(tmp_path):
    root = tmp_path / "bags"
    root.mkdir()
    circle_bag(root / "good", "ros1")
    circle_bag(root / "good2", "mcap")
    (root / "broken.bag").write_bytes(b"#ROSBAG V2.0\n" + b"\x00garbage" * 50)
    (root / "notes.txt").write_text("field notes")
    result = formats.read_dataset(rosbag, root)
    assert sorted(s.name for s in result.sequences) == ["good", "good2"]
    kinds = {Path(s.path).name: s.kind for s in result.skipped}
    assert kinds == {"broken.bag": FAILED, "notes.txt": NOT_A_RECORDING}
    failed = next(s for s in result.skipped if s.kind == FAILED)
    assert "broken.bag" in failed.reason and "ROS bag" in failed.reason
    with pytest.raises(DataFormatError):
        formats.read_dataset(rosbag, root, strict=True)


# ---- export and round trip ---------------------------------------------------------------------

def _pedestrian(n=800, seed=3) -> ImuSequence:
    rng = np.random.default_rng(seed)
    t = 12.5 + np.arange(n) / 200.0 + rng.uniform(-1e-4, 1e-4, n)  # not on a ns grid, not starting at 0
    yaw = 0.3 * t
    q = np.stack([np.cos(yaw / 2), 0.1 * np.ones(n), np.zeros(n), np.sin(yaw / 2)], axis=1)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    p = np.stack([np.sin(yaw), 1 - np.cos(yaw), 0.02 * np.sin(10 * t)], axis=1)
    v = np.gradient(p, t, axis=0)
    valid = np.ones(n, dtype=bool)
    valid[300:320] = False  # lost tracking: 20 samples
    p[~valid] = np.nan
    v[~valid] = np.nan
    q_nan = q.copy()
    q_nan[~valid] = np.nan
    return ImuSequence(name="walk_01", t=t, gyro=rng.normal(0, 0.3, (n, 3)), accel=rng.normal(0, 1, (n, 3)) + [0, 0, 9.81],
                       platform="pedestrian", device_q=q, gt_p=p + [0.1, 0.0, 0.3], gt_q=q_nan,
                       gt_v=v, body_p=p, body_q=q_nan, gt_valid=valid,
                       meta={"t0_ns": 1_650_000_000_000_000_001, "device": "phone"})


def _assert_round_trip(seq: ImuSequence, back: ImuSequence) -> None:
    assert back.name == seq.name and back.platform == seq.platform and back.meta["t0_ns"] == seq.meta["t0_ns"]
    assert np.abs(back.t - (seq.t - seq.t[0])).max() <= 0.5e-9 + 1e-15  # to the nanosecond
    np.testing.assert_array_equal(back.gyro, seq.gyro)
    np.testing.assert_array_equal(back.accel, seq.accel)
    # resample_ground_truth brackets a sample that sits exactly on a knot with the knot before it,
    # so the first pose after a hole reads back invalid (documented in rosbag's docstring)
    first_after_hole = np.r_[False, ~seq.valid[:-1] & seq.valid[1:]]
    np.testing.assert_array_equal(back.valid, seq.valid & ~first_after_hole)
    ok = back.valid
    np.testing.assert_array_equal(back.gt_p[ok], seq.gt_p[ok])
    np.testing.assert_array_equal(back.body_p[ok], seq.body_p[ok])
    for a, b in ((back.gt_q, seq.gt_q), (back.body_q, seq.body_q), (back.device_q, seq.device_q)):
        np.testing.assert_allclose(frames.canonical(a[ok]), frames.canonical(b[ok]), atol=1e-12)  # q ~ -q
    assert np.isnan(back.gt_p[~ok]).all()


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_export_then_read_gives_the_same_samples(tmp_path, storage):
    seq = _pedestrian()
    written = rosbag.write([seq], tmp_path / "out", storage=storage)
    assert written == [tmp_path / "out" / "walk_01"]
    suffix = {"mcap": ".mcap", "sqlite3": ".db3"}[storage]
    assert any(p.suffix == suffix for p in written[0].iterdir())
    assert not any(p.name.endswith(".partial") for p in tmp_path.iterdir())
    (back,) = rosbag.read(tmp_path / "out")
    _assert_round_trip(seq, back)
    assert back.meta["gt_topic"] == rosbag.EXPORT_GT_TOPIC and back.meta["body_topic"] == rosbag.EXPORT_BODY_TOPIC


def test_failed_export_leaves_nothing_behind(tmp_path):
    bad = _pedestrian().replace(gt_q=None)
    with pytest.raises(SequenceError):
        rosbag.write([_pedestrian().replace(name="first"), bad], tmp_path / "out")
    assert list(tmp_path.iterdir()) == []


def test_cli_export_to_rosbag_and_data_info_on_the_bag_folder(tmp_path, capsys):
    seq = _pedestrian()
    store = DatasetStore(tmp_path / "store", create=True)
    store.add(seq, "val")
    out = tmp_path / "bags"
    assert main(["data", "export", "--to", "rosbag", str(tmp_path / "store"), str(out), "--option", "storage=sqlite3"]) == 0
    assert "wrote 1 sequence(s) in rosbag layout" in capsys.readouterr().out
    circle_bag(out / "robot", "ros1")
    (out / "README.txt").write_text("not a bag")
    assert main(["data", "info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["format"] == "rosbag"
    rows = {r["name"]: r for r in info["sequences"]}
    assert rows["walk_01"]["platform"] == "pedestrian" and rows["walk_01"]["split"] == "val"
    assert rows["robot"]["platform"] == "quadruped" and rows["robot"]["samples"] == N and rows["robot"]["ground_truth"]
    assert [s["kind"] for s in info["skipped"]] == [NOT_A_RECORDING]
    # reader options pass through, and a typo is refused in one line
    assert main(["data", "info", str(out), "--json", "--option", "platform=legged"]) == 0
    assert {r["platform"] for r in json.loads(capsys.readouterr().out)["sequences"]} == {"legged"}
    assert main(["data", "info", str(out), "--option", "imu_topik=/imu"]) == 2
    assert "imu_topik" in capsys.readouterr().err
