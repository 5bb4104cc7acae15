"""WindowDataset: lazy index, content, seeded augmentation, workers and bounded open files."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch
from helpers_windows import tumbling_sequence
from scipy.spatial.transform import Rotation
from torch.utils.data import DataLoader

from xionet_sim import frames
from xionet_sim.data.dataset import Augment, SequenceGroupSampler, WindowDataset
from xionet_sim.data.store import DatasetStore
from xionet_sim.data.windows import WINDOW, WindowSpec, attitude_for, make_windows, window_starts
from xionet_sim.errors import SequenceError, StoreError

SPEC = WindowSpec(stride=20)


def with_invalid_span(seq, lo, hi):
    valid = np.ones(len(seq), dtype=bool)
    valid[lo:hi] = False
    p = seq.gt_p.copy()
    p[lo:hi] = np.nan  # invalid ground truth is NaN on disk, as the readers write it
    q = seq.gt_q.copy()
    q[lo:hi] = np.nan
    return seq.replace(gt_valid=valid, gt_p=p, gt_q=q)


@pytest.fixture
def sequences():
    return {
        "a_quad": tumbling_sequence(1000, seed=0, name="a_quad", platform="quadruped"),
        "b_ped": tumbling_sequence(900, seed=1, name="b_ped", platform="pedestrian", body=True),
        "c_gap": with_invalid_span(tumbling_sequence(1200, seed=2, name="c_gap", platform="quadruped"), 500, 520),
        "d_val": tumbling_sequence(700, seed=3, name="d_val", platform="pedestrian"),
    }


@pytest.fixture
def store(tmp_path, sequences):
    st = DatasetStore(tmp_path / "store", create=True)
    for name, seq in sequences.items():
        st.add(seq, "val" if name == "d_val" else "train")
    return st


def test_index_and_content_match_make_windows(store, sequences):
    ds = WindowDataset(store, "train", SPEC)
    assert ds.sequence_names == ["a_quad", "b_ped", "c_gap"]
    assert ds.platforms == ("pedestrian", "quadruped")
    expected_len = 0
    for s, name in enumerate(ds.sequence_names):
        seq = sequences[name]
        starts = window_starts(seq, SPEC, "gt")
        X, Y = make_windows(seq, starts, SPEC, attitude_for(seq, "gt"))
        mine = np.flatnonzero(ds.index[:, 0] == s)
        np.testing.assert_array_equal(ds.index[mine, 1], starts)
        for m, k in enumerate(mine):
            item = ds[int(k)]
            assert item["x"].dtype == torch.float32 and item["x"].shape == (6, WINDOW)
            assert item["y"].dtype == torch.float32 and item["y"].shape == (3,)
            assert item["platform"].dtype == torch.int64
            assert ds.platforms[int(item["platform"])] == seq.platform
            assert (item["seq"], item["start"]) == (s, int(starts[m]))
            np.testing.assert_allclose(item["x"].numpy(), X[m], atol=2e-5)
            np.testing.assert_allclose(item["y"].numpy(), Y[m], atol=1e-6)
        expected_len += starts.size
    assert len(ds) == expected_len
    assert ds.window_counts_by_platform() == {
        "pedestrian": window_starts(sequences["b_ped"], SPEC).size,
        "quadruped": window_starts(sequences["a_quad"], SPEC).size + window_starts(sequences["c_gap"], SPEC).size,
    }


def test_index_skips_windows_touching_invalid_ground_truth(store):
    ds = WindowDataset(store, "train", SPEC)
    c = ds.sequence_names.index("c_gap")
    starts = ds.index[ds.index[:, 0] == c, 1]
    assert starts.size > 0
    assert not np.any((starts <= 519) & (starts + WINDOW >= 500))
    # every grid start that does not touch the invalid span is kept
    grid = np.arange(0, 1200 - WINDOW, SPEC.stride)
    np.testing.assert_array_equal(starts, grid[~((grid <= 519) & (grid + WINDOW >= 500))])
    for k in np.flatnonzero(ds.index[:, 0] == c):
        assert np.isfinite(ds[int(k)]["x"].numpy()).all()


def test_pedestrian_items_use_the_body_target(store, sequences):
    ds = WindowDataset(store, "train", SPEC, names=["b_ped"])
    seq = sequences["b_ped"]
    R_ws = attitude_for(seq, "gt")
    item = ds[3]
    i = item["start"]
    R_yaw = frames.yaw_rotation(frames.heading_of(R_ws[i]))
    np.testing.assert_allclose(item["y"].numpy(), R_yaw.T @ (seq.body_p[i + WINDOW] - seq.body_p[i]), atol=1e-6)


def test_selection_by_split_platform_and_names(store):
    assert WindowDataset(store, "val", SPEC).sequence_names == ["d_val"]
    assert WindowDataset(store, None, SPEC).sequence_names == ["a_quad", "b_ped", "c_gap", "d_val"]
    quad = WindowDataset(store, "train", SPEC, platforms=("quadruped",))
    assert quad.sequence_names == ["a_quad", "c_gap"] and quad.platforms == ("quadruped",)
    assert set(quad.item_platforms.tolist()) == {0}
    # a fixed label order is kept even when a platform is absent from the split
    fixed = WindowDataset(store, "val", SPEC, platforms=("quadruped", "pedestrian"))
    assert int(fixed[0]["platform"]) == 1
    assert fixed.window_counts_by_platform()["quadruped"] == 0
    assert WindowDataset(store.root, "train", SPEC, names=["c_gap"]).sequence_names == ["c_gap"]
    with pytest.raises(StoreError, match="d_val"):
        WindowDataset(store, "train", SPEC, names=["d_val"])
    with pytest.raises(StoreError, match="no sequences"):
        WindowDataset(store, "test", SPEC)
    with pytest.raises(StoreError, match="split"):
        WindowDataset(store, "training", SPEC)


def test_missing_attitude_and_wrong_rate_name_file_and_field(tmp_path):
    st = DatasetStore(tmp_path / "s", create=True)
    st.add(tumbling_sequence(600, name="noq"), "train")
    with pytest.raises(SequenceError, match=r"noq\.h5: field 'device_q'"):
        WindowDataset(st, "train", SPEC, attitude="device")
    slow = tumbling_sequence(600, name="slow")
    st.add(slow.replace(t=slow.t * 2.0), "val")
    with pytest.raises(SequenceError, match=r"slow\.h5: field 't'.*100.00 Hz"):
        WindowDataset(st, "val", SPEC)


def test_device_attitude_is_read_from_device_q(tmp_path):
    seq = tumbling_sequence(600, name="dev")
    tilt = frames.rotmat_to_quat(frames.so3_exp([0.05, 0.0, 0.0]))
    dev = frames.quat_multiply(seq.gt_q, tilt)  # a device estimate off by a fixed 0.05 rad
    st = DatasetStore(tmp_path / "s", create=True)
    st.add(seq.replace(device_q=dev), "train")
    gt, device = WindowDataset(st, "train", SPEC), WindowDataset(st, "train", SPEC, attitude="device")
    X, _ = make_windows(seq.replace(gt_q=dev), window_starts(seq, SPEC), SPEC, attitude_for(seq.replace(device_q=dev), "device"))
    np.testing.assert_allclose(device[0]["x"].numpy(), X[0], atol=2e-5)
    assert np.abs(device[0]["x"].numpy() - gt[0]["x"].numpy()).max() > 0.1


def _plain_and(store, aug, **kw):
    return WindowDataset(store, "train", SPEC, **kw), WindowDataset(store, "train", SPEC, augment=aug, seed=7, **kw)


def test_random_yaw_rotates_input_and_target_together(store):
    plain, rot = _plain_and(store, Augment(random_yaw=True))
    yaws = []
    for k in range(0, len(plain), 5):
        a, b = plain[k], rot[k]
        y0, y1 = a["y"].numpy().astype(float), b["y"].numpy().astype(float)
        np.testing.assert_allclose(np.linalg.norm(y1), np.linalg.norm(y0), rtol=1e-5)
        assert y1[2] == pytest.approx(y0[2], abs=1e-6)
        psi = np.arctan2(y1[1], y1[0]) - np.arctan2(y0[1], y0[0])  # the yaw read from the target
        Rz = frames.yaw_rotation(psi)
        x0, x1 = a["x"].numpy().astype(float), b["x"].numpy()
        np.testing.assert_allclose(x1[:3], Rz @ x0[:3], atol=1e-4)
        np.testing.assert_allclose(x1[3:], Rz @ x0[3:], atol=1e-4)
        yaws.append(np.mod(psi, 2 * np.pi))
    assert np.std(yaws) > 1.0  # spread over the circle, not a constant


def test_random_yaw_only_on_the_platforms_it_names(store):
    """``random_yaw_platforms=("pedestrian",)``: pedestrian windows turn exactly as with the yaw
    on everywhere (same draws), quadruped windows keep their frame and their other augmentations."""
    aug = {"gyro_bias_sigma": 0.01, "gravity_tilt_deg": 2.0}
    everywhere = WindowDataset(store, "train", SPEC, augment=Augment(random_yaw=True, **aug), seed=7)
    nowhere = WindowDataset(store, "train", SPEC, augment=Augment(**aug), seed=7)
    ped_only = WindowDataset(store, "train", SPEC, seed=7,
                             augment=Augment(random_yaw=True, random_yaw_platforms=("pedestrian",), **aug))
    platforms = ped_only.item_platforms
    seen = set()
    for k in range(0, len(ped_only), 3):
        name = ped_only.platforms[int(platforms[k])]
        want = everywhere[k] if name == "pedestrian" else nowhere[k]
        got = ped_only[k]
        np.testing.assert_array_equal(got["x"].numpy(), want["x"].numpy())
        np.testing.assert_array_equal(got["y"].numpy(), want["y"].numpy())
        seen.add(name)
    assert seen == {"pedestrian", "quadruped"}
    assert Augment(random_yaw=True).yaw_for("quadruped")
    assert not Augment(random_yaw=False, random_yaw_platforms=("quadruped",)).yaw_for("quadruped")


def test_gravity_tilt_moves_gravity_but_not_the_target(store):
    max_deg = 5.0
    plain, tilted = _plain_and(store, Augment(gravity_tilt_deg=max_deg))
    rotvecs = []
    for k in range(0, len(plain), 7):
        a, b = plain[k], tilted[k]
        np.testing.assert_array_equal(b["y"].numpy(), a["y"].numpy())
        # one rotation for the whole window: recover it from the 200 accel samples (Kabsch)
        g0, g1 = a["x"].numpy()[3:].astype(float), b["x"].numpy()[3:].astype(float)
        R, _ = Rotation.align_vectors(g1.T, g0.T)
        np.testing.assert_allclose(R.apply(g0.T), g1.T, atol=1e-4)
        w0, w1 = a["x"].numpy()[:3].astype(float), b["x"].numpy()[:3].astype(float)
        np.testing.assert_allclose(R.apply(w0.T), w1.T, atol=1e-4)  # gyro rotated by the same tilt
        rotvecs.append(np.degrees(R.as_rotvec()))
    rotvecs = np.array(rotvecs)
    assert np.all(np.abs(rotvecs[:, 2]) < 1e-3)  # about a horizontal axis
    tilt = np.linalg.norm(rotvecs, axis=1)
    assert tilt.max() <= max_deg + 1e-3 and tilt.max() > 0.5 * max_deg and tilt.min() < 0.5 * max_deg


def test_bias_is_constant_in_the_sensor_frame(store):
    sigma = 0.05
    plain, biased = _plain_and(store, Augment(gyro_bias_sigma=sigma))
    for k in (0, 11, 40):
        d = biased[k]["x"].numpy()[:3].astype(float) - plain[k]["x"].numpy()[:3].astype(float)  # R_nw(t) b
        norms = np.linalg.norm(d, axis=0)
        np.testing.assert_allclose(norms, norms[0], rtol=2e-3)  # a rotated constant vector
        assert 0.0 < norms[0] < 6 * sigma
        # the attitude tumbles, so the bias seen in the network frame turns with it
        assert np.degrees(np.arccos(np.clip(d[:, 0] @ d[:, -1] / norms[0] ** 2, -1, 1))) > 2.0
        np.testing.assert_array_equal(biased[k]["x"].numpy()[3:], plain[k]["x"].numpy()[3:])
        np.testing.assert_array_equal(biased[k]["y"].numpy(), plain[k]["y"].numpy())
    _, accel_biased = _plain_and(store, Augment(accel_bias_sigma=0.2))
    d = accel_biased[5]["x"].numpy()[3:] - plain[5]["x"].numpy()[3:]
    assert np.abs(d).max() > 1e-3
    np.testing.assert_array_equal(accel_biased[5]["x"].numpy()[:3], plain[5]["x"].numpy()[:3])


def test_augmentation_is_a_function_of_seed_epoch_and_item(store):
    aug = Augment(random_yaw=True, gyro_bias_sigma=0.01, accel_bias_sigma=0.1, gravity_tilt_deg=3.0)
    a = WindowDataset(store, "train", SPEC, augment=aug, seed=1)
    b = WindowDataset(store, "train", SPEC, augment=aug, seed=1)
    c = WindowDataset(store, "train", SPEC, augment=aug, seed=2)
    order = [9, 2, 30, 2]
    first = [a[k]["x"].numpy().copy() for k in order]
    for k, x in zip(reversed(order), reversed(first)):  # the reading order does not matter
        np.testing.assert_array_equal(b[k]["x"].numpy(), x)
    assert not np.allclose(c[9]["x"].numpy(), first[0])
    a.set_epoch(1)
    assert not np.allclose(a[9]["x"].numpy(), first[0])
    a.set_epoch(0)
    np.testing.assert_array_equal(a[9]["x"].numpy(), first[0])
    # no augmentation means no randomness at all
    plain = WindowDataset(store, "train", SPEC, augment=Augment(), seed=5)
    plain.set_epoch(3)
    np.testing.assert_array_equal(plain[9]["x"].numpy(), WindowDataset(store, "train", SPEC)[9]["x"].numpy())


def test_dataloader_workers_give_identical_batches(store):
    aug = Augment(random_yaw=True, accel_bias_sigma=0.1)
    ds = WindowDataset(store, "train", WindowSpec(stride=40), augment=aug, seed=3, cache_sequences=2)
    ds.set_epoch(2)
    batches = {}
    for workers in (0, 2):
        loader = DataLoader(ds, batch_size=8, shuffle=False, num_workers=workers)
        batches[workers] = list(loader)
    assert len(batches[0]) == len(batches[2]) > 1
    for b0, b2 in zip(batches[0], batches[2]):
        assert set(b0) == {"x", "y", "platform", "seq", "start"}
        assert b0["x"].shape[1:] == (6, WINDOW) and b0["platform"].dtype == torch.int64
        for key in b0:
            torch.testing.assert_close(b0[key], b2[key], rtol=0, atol=0)


def test_open_files_are_bounded_and_eviction_is_transparent(store):
    ds = WindowDataset(store, None, SPEC, cache_sequences=2)
    assert ds.open_sequences == 0  # construction reads the index and closes every file
    firsts = [int(np.flatnonzero(ds.index[:, 0] == s)[0]) for s in range(4)]
    reference = [ds[k]["x"].numpy().copy() for k in firsts]
    assert ds.open_sequences == 2
    for _ in range(2):
        for k, x in zip(firsts[::-1], reference[::-1]):
            np.testing.assert_array_equal(ds[k]["x"].numpy(), x)
            assert ds.open_sequences <= 2
    # the dataset pickles without its open files (what a spawned worker receives)
    clone = pickle.loads(pickle.dumps(ds))
    assert clone.open_sequences == 0
    np.testing.assert_array_equal(clone[firsts[1]]["x"].numpy(), reference[1])
    ds.close()
    assert ds.open_sequences == 0
    with pytest.raises(IndexError):
        ds[len(ds)]


def test_sequence_group_sampler_visits_every_item_once_within_groups(store):
    ds = WindowDataset(store, None, SPEC, cache_sequences=2)
    sampler = SequenceGroupSampler(ds, seed=4)
    order = list(sampler)
    assert sorted(order) == list(range(len(ds)))
    seqs = ds.index[order, 0]
    # 4 sequences in groups of 2: the first 2 seen are finished before the other 2 start
    spans = sorted((int(np.flatnonzero(seqs == s)[0]), int(np.flatnonzero(seqs == s)[-1])) for s in range(4))
    assert max(spans[0][1], spans[1][1]) < min(spans[2][0], spans[3][0])
    assert spans[0][1] > spans[1][0]  # and within a group the windows are interleaved
    assert order == list(SequenceGroupSampler(ds, seed=4))
    sampler.set_epoch(1)
    assert list(sampler) != order
    # served through a DataLoader, the files in use stay within the cache
    for batch in DataLoader(ds, batch_size=16, sampler=SequenceGroupSampler(ds, seed=0)):
        assert ds.open_sequences <= 2


def test_compressed_files_are_read_through_h5py_with_the_same_items(store, tmp_path):
    """Store files are memory-mapped; a gzip-chunked copy (another tool's writer) falls back
    to h5py reads and must serve identical windows."""
    import h5py

    mapped = WindowDataset(store, "train", SPEC, augment=Augment(random_yaw=True), seed=1)
    assert all(mapped.memory_mapped)
    expected = [mapped[k] for k in range(0, len(mapped), 9)]
    for name in store.names("train"):
        path = store.path_of(name)
        packed = path.with_suffix(".gz.h5")
        with h5py.File(path, "r") as src, h5py.File(packed, "w") as dst:
            for key, value in src.attrs.items():
                dst.attrs[key] = value
            for key in src:
                dst.create_dataset(key, data=src[key][()], chunks=True, compression="gzip")
        packed.replace(path)
    packed_ds = WindowDataset(store, "train", SPEC, augment=Augment(random_yaw=True), seed=1)
    assert not any(packed_ds.memory_mapped)
    for a, k in zip(expected, range(0, len(mapped), 9)):
        b = packed_ds[k]
        torch.testing.assert_close(a["x"], b["x"], rtol=0, atol=0)
        torch.testing.assert_close(a["y"], b["y"], rtol=0, atol=0)
    # the first dataset's offsets describe files that are gone: it refuses, never reads garbage
    mapped.close()
    with pytest.raises(StoreError, match="changed since the dataset was indexed"):
        mapped[0]


def test_real_tyrex_windows_integrate_to_their_targets(tmp_path, tyrex_root):
    """On real phone data with motion-capture attitude, the network-frame input and target
    agree: the window's mean specific force minus g integrates to the motion capture's
    velocity change, and integrating twice from the initial velocity gives the target
    displacement. An input in the wrong frame (turned 90 deg) fails the same check."""
    tyrex = pytest.importorskip("xionet_sim.data.formats.tyrex")
    from xionet_sim.data.sequence import resample
    from xionet_sim.data.windows import heading_frame

    st = DatasetStore(tmp_path / "tyrex", create=True)
    seqs = {}
    for seq in tyrex.read(tyrex_root):
        seqs[seq.name] = resample(seq, 200.0)
        st.add(seqs[seq.name], "train")
    ds = WindowDataset(st, "train", WindowSpec(stride=100))
    assert len(ds.sequence_names) == len(tyrex.sequences(tyrex_root)) and ds.platforms == ("pedestrian",)
    dt, g = 1.0 / 200.0, np.array([[0.0], [0.0], [frames.GRAVITY]])
    dv_imu, dv_gt, y_imu, y_gt = [], [], [], []
    for s, name in enumerate(ds.sequence_names):
        seq = seqs[name]
        R_ws = attitude_for(seq, "gt")
        v = np.gradient(seq.target_p, seq.t, axis=0)
        for k in np.flatnonzero(ds.index[:, 0] == s):
            item = ds[int(k)]
            i = item["start"]
            if not (np.isfinite(v[i]).all() and np.isfinite(v[i + WINDOW]).all()):
                continue
            full_scale = (seq.meta.get("accel_range_g") or np.inf) * 9.80665
            if np.abs(seq.accel[i : i + WINDOW]).max() >= 0.98 * full_scale:
                continue  # a clipped accelerometer (Nexus 5 running in hand) cannot integrate
            lin = item["x"].numpy()[3:].astype(float) - g  # network-frame acceleration
            R_yaw = heading_frame(R_ws[i])
            dv_imu.append(lin.sum(axis=1) * dt)
            dv_gt.append(R_yaw.T @ (v[i + WINDOW] - v[i]))
            vel = (R_yaw.T @ v[i])[:, None] + np.cumsum(lin, axis=1) * dt
            y_imu.append(vel.sum(axis=1) * dt)
            y_gt.append(item["y"].numpy())
    dv_imu, dv_gt, y_imu, y_gt = map(np.array, (dv_imu, dv_gt, y_imu, y_gt))
    assert len(dv_imu) > 400

    def corr(a, b):
        return [np.corrcoef(a[:, j], b[:, j])[0, 1] for j in (0, 1)]

    assert min(corr(dv_imu, dv_gt)) > 0.9  # measured 0.96-0.995 per recording
    assert min(corr(y_imu, y_gt)) > 0.9
    assert np.median(np.linalg.norm(y_gt[:, :2], axis=1)) > 0.5  # walking: ~0.7-1 m per window
    turned = dv_imu @ frames.yaw_rotation(np.pi / 2).T
    assert max(abs(c) for c in corr(turned, dv_gt)) < 0.5
