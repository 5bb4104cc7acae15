"""Platform classifier (accuracy on held-out windows of two gaits) and the router."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation
from torch import nn
from torch.utils.data import Dataset

from xionet_sim import frames
from xionet_sim.errors import ModelError
from xionet_sim.models import registry
from xionet_sim.models.classifier import PlatformClassifier, Router

torch.set_num_threads(1)
RATE = 200.0
PLATFORMS = ("pedestrian", "quadruped")


def gait_window(kind: str, rng: np.random.Generator) -> np.ndarray:
    """A [6, 200] network-frame window of a walking-like or trotting-like gait.

    Walking: steps at 1.7-2.1 Hz, vertical bounce of 2-4 m/s^2 with 15 Hz heel-strike bursts,
    lateral sway and yaw at the stride frequency. Trotting: diagonal-pair footfalls at
    5.0-6.0 Hz (0.33-0.4 s gait period), roll/pitch rocking at the gait frequency, no heel strike.
    """
    t = np.arange(200) / RATE
    ph = rng.uniform(0, 2 * np.pi, 6)
    x = np.zeros((6, 200))
    if kind == "pedestrian":
        f = rng.uniform(1.7, 2.1)
        amp = rng.uniform(2.0, 4.0)
        x[5] = frames.GRAVITY + amp * np.sin(2 * np.pi * f * t + ph[0])
        since = (t * f + ph[1] / (2 * np.pi)) % 1.0 / f
        x[5] += rng.uniform(3, 8) * np.exp(-since / 0.03) * np.sin(2 * np.pi * 15 * since)
        x[3] = 0.5 * amp * np.sin(2 * np.pi * f * t + ph[2])
        x[4] = 0.8 * np.sin(np.pi * f * t + ph[3])
        x[2] = 0.3 * np.sin(np.pi * f * t + ph[4])
        x[0] = 0.2 * np.sin(2 * np.pi * f * t + ph[5])
    else:
        f = rng.uniform(5.0, 6.0)
        amp = rng.uniform(1.5, 3.5)
        x[5] = frames.GRAVITY + amp * np.sin(2 * np.pi * f * t + ph[0])
        x[3] = 0.3 * amp * np.sin(2 * np.pi * f * t + ph[1])
        x[0] = 0.6 * np.sin(np.pi * f * t + ph[2])
        x[1] = 0.4 * np.sin(np.pi * f * t + ph[3])
        x[2] = 0.1 * np.sin(0.5 * t + ph[4])
    x[3:5] += rng.uniform(-0.5, 0.5, (2, 1))  # attitude errors leak gravity into x/y
    x += rng.normal(0, [[0.02]] * 3 + [[0.15]] * 3, (6, 200))
    return x.astype(np.float32)


class GaitWindows(Dataset):
    """In-memory windows with the WindowDataset item layout."""

    platforms = PLATFORMS

    def __init__(self, n: int, seed: int):
        rng = np.random.default_rng(seed)
        self.labels = rng.integers(0, 2, n)
        self.x = np.stack([gait_window(PLATFORMS[k], rng) for k in self.labels])

    def __len__(self):
        return len(self.labels)

    def __getitem__(self, i):
        return {"x": torch.from_numpy(self.x[i]), "y": torch.zeros(3), "platform": torch.tensor(int(self.labels[i])),
                "seq": 0, "start": int(i)}


def _accuracy(model, ds) -> float:
    model.eval()
    with torch.no_grad():
        logits = model(torch.from_numpy(ds.x))
    return float((logits.argmax(-1).numpy() == ds.labels).mean())


def test_presets_shapes_and_kaiming_init():
    for preset in ("cpu", "paper"):
        model = registry.build("classifier", preset, n_platforms=3)
        assert model(torch.randn(4, 6, 200)).shape == (4, 3)
    torch.manual_seed(0)
    model = PlatformClassifier(2, channels=(64, 128, 256), kernel=7)
    conv = model.features[4]  # second conv: fan_in 64 * 7
    assert conv.weight.std().item() == pytest.approx(np.sqrt(2 / (64 * 7)), rel=0.05)
    with pytest.raises(ModelError):
        PlatformClassifier(1)


def test_presets_ignore_a_constant_horizontal_accel_offset(tmp_path):
    """A tilt error of the window's attitude adds ``g sin(error)`` to the horizontal accel
    channels: the presets' classifier gives the same logits with and without it, a classifier
    without the centring does not, and a classifier checkpoint written before the centring
    (format 2) loads without it, as it was trained."""
    from xionet_sim.train.checkpoint import load_checkpoint, read_checkpoint, save_checkpoint

    torch.manual_seed(0)
    x = torch.randn(8, 6, 200)
    tilt = torch.zeros(1, 6, 1)
    tilt[0, 3, 0], tilt[0, 4, 0] = 0.5, -0.3  # ~3 and ~2 degrees of tilt error
    for preset in ("cpu", "paper"):
        model = registry.build("classifier", preset).eval()
        model.input_norm.std.fill_(2.0)  # centring holds after the input standardisation too
        with torch.no_grad():
            assert torch.allclose(model(x), model(x + tilt), atol=1e-5)
    plain = registry.build("classifier", "cpu", center_horizontal_accel=False).eval()
    with torch.no_grad():
        assert not torch.allclose(plain(x), plain(x + tilt), atol=1e-3)
    path = save_checkpoint(tmp_path / "old.pt", plain, name="classifier", preset="cpu", overrides={},
                           kind="classifier")
    payload = read_checkpoint(path)
    payload["format"] = 2
    torch.save(payload, path)
    old, _ = load_checkpoint(path)
    assert old.center_horizontal_accel is False
    with torch.no_grad():
        assert torch.equal(old(x), plain(x))
    with pytest.raises(ModelError, match="center_horizontal_accel"):
        PlatformClassifier(2, in_channels=3, center_horizontal_accel=True)


def test_classifier_separates_walking_from_trotting(tmp_path):
    from xionet_sim.train.config import TrainConfig
    from xionet_sim.train.trainer import train

    train_ds, val_ds, test_ds = GaitWindows(512, 0), GaitWindows(128, 1), GaitWindows(400, 2)
    cfg = TrainConfig(model="classifier", preset="cpu", epochs=4, batch_size=32, lr=3e-3, seed=0)
    result = train(cfg, tmp_path / "run", progress=False, datasets=(train_ds, val_ds))
    assert result.history[-1]["val_accuracy"] > 0.99
    from xionet_sim.train.checkpoint import load_checkpoint

    model, meta = load_checkpoint(result.checkpoint)
    assert meta["kind"] == "classifier" and meta["overrides"]["n_platforms"] == 2
    assert _accuracy(model, test_ds) > 0.99


def trot_sequence(duration: float, seed: int, name: str):
    """Synthetic quadruped stand-in: a trunk trotting at ~1 m/s with 0.36 s gait period,
    footfall bounce, roll/pitch rocking and slow turns; IMU from the exact kinematics."""
    from xionet_sim.data.sequence import ImuSequence

    rng = np.random.default_rng(seed)
    t = np.arange(int(duration * RATE)) / RATE
    f = 1 / rng.uniform(0.33, 0.39)
    yaw = 0.2 * t + 0.5 * np.sin(0.1 * t + rng.uniform(0, 6))
    roll = 0.05 * np.sin(2 * np.pi * f * t + rng.uniform(0, 6))
    pitch = 0.03 * np.sin(2 * np.pi * f * t + rng.uniform(0, 6))
    rot = Rotation.from_euler("ZYX", np.stack([yaw, pitch, roll], axis=1))
    speed = 1.0 + 0.1 * np.sin(0.3 * t)
    vel = np.stack([speed * np.cos(yaw), speed * np.sin(yaw), 0.02 * 2 * np.pi * 2 * f * np.cos(2 * np.pi * 2 * f * t)], 1)
    p = np.cumsum(vel, axis=0) / RATE
    acc_w = np.gradient(vel, t, axis=0)
    accel = rot.inv().apply(acc_w + np.array([0, 0, frames.GRAVITY])) + 0.1 * rng.standard_normal((t.size, 3))
    rel = (rot[:-1].inv() * rot[1:]).as_rotvec() * RATE
    gyro = np.vstack([rel, rel[-1:]]) + 0.01 * rng.standard_normal((t.size, 3))
    return ImuSequence(name=name, t=t, gyro=gyro, accel=accel, platform="quadruped", gt_p=p, gt_q=frames.from_scipy(rot),
                       gt_v=vel, meta={"robot": "synthetic-trot"}, source={"kind": "test", "seed": seed})


def test_classifier_separates_tyrex_from_a_synthetic_quadruped(tmp_path, tyrex_root):
    """Real pedestrian windows (Tyrex; one recording held out) vs a synthetic trotting stand-in."""
    tyrex = pytest.importorskip("xionet_sim.data.formats.tyrex")
    from xionet_sim.data.dataset import WindowDataset
    from xionet_sim.data.sequence import resample
    from xionet_sim.data.store import DatasetStore
    from xionet_sim.data.windows import WindowSpec
    from xionet_sim.train.config import TrainConfig
    from xionet_sim.train.trainer import train

    store = DatasetStore(tmp_path / "store", create=True)
    real = sorted(tyrex.read(tyrex_root), key=lambda s: s.name)
    held_out = "Thibaud_iPhone5_NoDist_Swinging"
    for seq in real:
        store.add(resample(seq, RATE), "test" if seq.name == held_out else "train")
    for i in range(3):
        store.add(trot_sequence(60.0, i, f"trot{i}"), "train")
    store.add(trot_sequence(60.0, 9, "trot_test"), "test")
    store.add(trot_sequence(30.0, 7, "trot_val"), "val")
    store.add(resample(real[0], RATE).slice(0, 6000).replace(name="tyrex_val"), "val")

    cfg = TrainConfig(model="classifier", preset="cpu", data=(str(store.root),), window_stride=60, val_stride=200,
                      epochs=3, batch_size=64, lr=3e-3, platforms=PLATFORMS)
    result = train(cfg, tmp_path / "run", progress=False)
    from xionet_sim.train.checkpoint import load_checkpoint

    model, _ = load_checkpoint(result.checkpoint)
    test = WindowDataset(store, "test", spec=WindowSpec(stride=100), platforms=PLATFORMS)
    items = [test[i] for i in range(len(test))]
    x = torch.stack([it["x"] for it in items])
    labels = torch.stack([it["platform"] for it in items])
    with torch.no_grad():
        pred = model(x).argmax(-1)
    assert set(labels.tolist()) == {0, 1}
    for k in (0, 1):  # per class: the held-out real recording and the held-out trot
        assert (pred[labels == k] == k).float().mean().item() > 0.99, PLATFORMS[k]


class SignClassifier(nn.Module):
    """Logits that pick platform (x[:, 0, 0] > 0) + 2 * (x[:, 1, 0] > 0) among K = 4."""

    def forward(self, x):
        k = (x[:, 0, 0] > 0).long() + 2 * (x[:, 1, 0] > 0).long()
        scale = x[:, 2, 0].abs() * 5  # confidence grows with |x[:, 2, 0]|
        return nn.functional.one_hot(k, 4).float() * scale[:, None]


class TwoWayClassifier(nn.Module):
    """Logits that pick platform (x[:, 0, 0] > 0) of 2."""

    def forward(self, x):
        return nn.functional.one_hot((x[:, 0, 0] > 0).long(), 2).float() * 5.0


class ConstExpert(nn.Module):
    def __init__(self, value: float):
        super().__init__()
        self.value = value

    def forward(self, x):
        b = x.shape[0]
        disp = torch.full((b, 3), self.value) + x[:, 3, :3]
        return {"disp": disp, "cov": torch.eye(3).expand(b, 3, 3) * self.value}


def test_router_sends_each_window_to_its_argmax_expert():
    names = ["a", "b", "c", "d"]
    router = Router(SignClassifier(), {n: ConstExpert(float(i + 1)) for i, n in enumerate(names)}, names,
                    min_confidence=0.5)
    torch.manual_seed(0)
    x = torch.randn(64, 6, 200)
    out = router(x)
    k = (x[:, 0, 0] > 0).long() + 2 * (x[:, 1, 0] > 0).long()
    assert torch.equal(out["platform"], k)
    expected = (k.float() + 1)[:, None] + x[:, 3, :3]
    assert torch.allclose(out["disp"], expected)
    assert torch.allclose(out["cov"], torch.eye(3) * (k.float() + 1)[:, None, None])
    probs = torch.softmax(SignClassifier()(x), -1)
    assert torch.allclose(out["confidence"], probs.max(-1).values)
    assert torch.equal(out["low_confidence"], out["confidence"] < 0.5)
    assert out["low_confidence"].any() and not out["low_confidence"].all()
    index, conf, p = router.route(x)
    assert torch.equal(index, k) and p.shape == (64, 4) and torch.equal(conf, out["confidence"])


def test_router_with_real_models_and_errors():
    classifier = registry.build("classifier", "cpu", n_platforms=2).eval()
    experts = {p: registry.build("xionet", "cpu").eval() for p in PLATFORMS}
    router = Router(classifier, experts, PLATFORMS).eval()
    x = torch.randn(6, 6, 200)
    with torch.no_grad():
        out = router(x)
        for i in range(6):
            own = experts[PLATFORMS[int(out["platform"][i])]](x[i:i + 1])
            assert torch.allclose(out["disp"][i], own["disp"][0], atol=1e-6)
    assert out["cov"].shape == (6, 3, 3) and out["log_var"].shape == (6, 3)
    with pytest.raises(ModelError, match="no expert"):
        Router(classifier, {"pedestrian": experts["pedestrian"]}, PLATFORMS)


def test_quiet_windows_are_those_without_a_gait():
    from xionet_sim.models.classifier import QUIET_ACCEL_STD, quiet_windows

    rng = np.random.default_rng(3)
    moving = np.stack([gait_window(k, rng) for k in PLATFORMS * 4])
    assert not quiet_windows(moving).any()  # a walk and a trot swing the accelerometer by metres/s^2
    still = np.zeros((6, 200), np.float32)
    still[5] = frames.GRAVITY
    still[3:5] += 0.3  # a tilt error is a constant: still quiet
    still += rng.normal(0, 0.05, (6, 200)).astype(np.float32)  # a phone held still: 0.05 m/s^2 per axis
    assert quiet_windows(still) and quiet_windows(still[None]).shape == (1,)
    assert QUIET_ACCEL_STD < min(np.linalg.norm(w[3:].std(axis=1)) for w in moving) / 3


def test_routing_memory_routes_to_the_majority_of_the_last_seconds():
    from xionet_sim.models.classifier import HOLD_RATE_HZ, HOLD_S, RoutingMemory

    rng = np.random.default_rng(4)
    walk, still = gait_window("pedestrian", rng), np.full((6, 200), 0.01, np.float32)
    mem = RoutingMemory()  # windows 0.1 s apart, as the EKF asks for them
    assert mem.decide(still, 1, 0) == 1  # nothing to keep yet: the classifier decides
    assert [mem.decide(walk, 0, i) for i in (20, 40, 60)] == [0, 0, 0]
    assert mem.decide(walk, 1, 80) == 0  # one dissenting window is outvoted (0, 0, 0 : 1)
    assert mem.decide(still, 1, 100) == 0  # a quiet window: the majority of the recent moving ones
    assert mem.decide(walk, 1, 120) == 0 and mem.decide(walk, 1, 140) == 1  # 3 : 2, then a 3 : 3 tie (its own)
    assert mem.decide(still, 0, 160) == 1  # a quiet window's tie goes to the most recent
    assert mem.raw == [1, 0, 0, 0, 1, 1, 1, 1, 0]  # the classifier's own choices, every window
    # only the last HOLD_S seconds vote: after a long gap the old windows are gone
    later = 140 + round(HOLD_S * HOLD_RATE_HZ) + 1
    assert mem.decide(walk, 0, later) == 0 and [c for _, c in mem.recent] == [0]


def test_routing_memory_lets_a_true_change_through_within_half_the_hold():
    """At the EKF's 10 Hz updates: 10 s of one platform, then the other for good; the routed
    platform follows after about HOLD_S / 2, and a stray window never switches it."""
    from xionet_sim.models.classifier import HOLD_S, RoutingMemory

    rng = np.random.default_rng(6)
    walk = gait_window("pedestrian", rng)
    mem = RoutingMemory()
    raw = [0] * 100 + [1] * 100
    raw[50] = 1  # a stray window
    routed = [mem.decide(walk, k, 20 * n) for n, k in enumerate(raw)]
    assert routed[:100] == [0] * 100
    switch = routed.index(1, 100)
    assert (switch - 100) * 0.1 <= HOLD_S / 2 + 0.1 and routed[switch:] == [1] * (200 - switch)
    # without starts the windows are consecutive, one window apart (a network-only stream)
    seq = RoutingMemory()
    assert [seq.decide(walk, k) for k in (0, 0, 1, 1, 1)] == [0, 0, 0, 1, 1] and seq._next == 1000


def test_a_stream_router_holds_the_platform_through_quiet_windows_across_calls():
    """``Router(stream=True)`` routes a sequence's network-only windows as the EKF's sources do:
    every window goes to the recent moving windows' majority platform, also across the batches of
    one stream."""
    rng = np.random.default_rng(5)
    walk1 = torch.from_numpy(gait_window("pedestrian", rng))
    walk1[0, 0] = 1.0  # TwoWayClassifier: platform 1
    walk0 = walk1.clone()
    walk0[0, 0] = -1.0  # platform 0
    still = torch.full((6, 200), 0.01)  # quiet; x[0, 0] > 0: the classifier says platform 1
    names = ["a", "b"]
    experts = {n: ConstExpert(float(i + 1)) for i, n in enumerate(names)}
    first, second = torch.stack([walk0, walk0, still]), torch.stack([still, walk1, still])
    assert Router(TwoWayClassifier(), experts, names)(first)["platform"].tolist() == [0, 0, 1]
    stream = Router(TwoWayClassifier(), experts, names, stream=True)
    assert stream(first)["platform"].tolist() == [0, 0, 0]
    out = stream(second)  # the next batch of the same stream: the memory carries over
    assert out["platform"].tolist() == [0, 0, 0]  # the majority of the moving (0, 0, 1), the moving one too
    assert torch.allclose(out["disp"][0], torch.full((3,), 1.0) + second[0, 3, :3])  # expert "a"
