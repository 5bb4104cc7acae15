"""Small synthetic data shared by the tests."""

from __future__ import annotations

import numpy as np


def make_sequence(n: int = 2000, rate: float = 200.0, seed: int = 0, name: str = "synthetic", platform: str = "pedestrian"):
    """A short sequence with plausible values: slow circle walk, gravity on the z axis."""
    from xionet_sim.data.sequence import ImuSequence

    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    gyro = 0.01 * rng.standard_normal((n, 3)) + np.array([0.0, 0.0, 0.2])
    accel = 0.05 * rng.standard_normal((n, 3)) + np.array([0.0, 0.0, 9.81])
    yaw = 0.2 * t
    q = np.stack([np.cos(yaw / 2), np.zeros(n), np.zeros(n), np.sin(yaw / 2)], axis=1)
    p = np.stack([5 * np.sin(yaw), 5 * (1 - np.cos(yaw)), np.zeros(n)], axis=1)
    v = np.gradient(p, t, axis=0)
    return ImuSequence(name=name, t=t, gyro=gyro, accel=accel, platform=platform, gt_p=p, gt_q=q, gt_v=v,
                       meta={"device": "synthetic"}, source={"kind": "test", "seed": seed})


def make_training_store(root):
    """A tiny native store to train on: two synthetic training sequences and one validation one."""
    from xionet_sim.data.store import DatasetStore

    st = DatasetStore(root, create=True)
    for i in range(2):
        st.add(make_sequence(800, seed=i, name=f"tr{i}"), "train")
    st.add(make_sequence(600, seed=7, name="va0"), "val")
    return st
