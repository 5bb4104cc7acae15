"""A cheap analytic simulator for generator tests (importable by spawned workers: tests/ is on sys.path).

Motion: the sensor drives a circle of radius ``radius`` at constant speed, yaw following the
velocity, at a 1000 Hz physics rate; its ideal IMU goes through the real :class:`ImuModel`.
Options: ``radius`` (m), ``speed`` (m/s), ``fall_below`` (an attempt whose seed modulo 4 is
below this "falls"), ``nan_gyro`` (return a gyro with a NaN, unvalidated: a broken simulator),
``sleep_s`` (wall-clock seconds each call takes: a slow simulator, for lifecycle tests). Each
call appends its seed to the file named by $XIONET_FAKE_SIM_LOG.
"""

from __future__ import annotations

import os
import time

import numpy as np

from xionet_sim.data.sequence import ImuSequence, resample, validate
from xionet_sim.errors import ConfigError, SimulationError
from xionet_sim.sim.imu import ImuModel, get_preset

ENTRY_POINT = "helpers_fakesim:simulate_sequence"
KNOWN_OPTIONS = {"radius", "speed", "fall_below", "nan_gyro", "sleep_s"}
PHYSICS_HZ = 1000.0


def check_options(platform: str, options: dict) -> None:
    unknown = sorted(set(options) - KNOWN_OPTIONS)
    if unknown:
        raise ConfigError(f"fake simulator options: unknown field(s) {', '.join(unknown)}; known: {', '.join(sorted(KNOWN_OPTIONS))}")


def simulate_sequence(platform: str, duration: float, seed: int, imu: str, options: dict) -> ImuSequence:
    check_options(platform, options)
    log = os.environ.get("XIONET_FAKE_SIM_LOG")
    if log:
        with open(log, "a") as f:
            f.write(f"{seed}\n")
    time.sleep(float(options.get("sleep_s", 0.0)))
    if seed % 4 < int(options.get("fall_below", 0)):
        raise SimulationError(f"fake fall (seed {seed})")
    rng = np.random.default_rng(seed)
    radius = float(options.get("radius", 5.0)) * (1 + 0.1 * rng.uniform())
    speed = float(options.get("speed", 1.0))
    w = speed / radius
    t = np.arange(round(duration * PHYSICS_HZ) + 1) / PHYSICS_HZ
    yaw = w * t
    p = radius * np.stack([np.sin(yaw), 1 - np.cos(yaw), np.zeros_like(t)], axis=1)
    v = speed * np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(t)], axis=1)
    # sensor x along the velocity: centripetal acceleration w * speed along sensor +y
    accel = np.tile([0.0, w * speed, 9.81], (t.size, 1))
    gyro = np.tile([0.0, 0.0, w], (t.size, 1))
    reading = ImuModel(get_preset(imu), rng).measure(t, gyro, accel)
    i = reading.index
    q = np.stack([np.cos(yaw / 2), 0 * t, 0 * t, np.sin(yaw / 2)], axis=1)
    seq = ImuSequence(name=f"fake_{seed}", t=reading.t, gyro=reading.gyro, accel=reading.accel, platform="quadruped",
                      gt_p=p[i], gt_q=q[i], gt_v=v[i], meta={"robot": platform, "radius_m": radius},
                      source={"simulator": "fake"})
    if abs(seq.rate_hz - 200.0) > 1e-6 or get_preset(imu).timestamp_jitter > 0:
        seq = resample(seq, 200.0)
    if options.get("nan_gyro"):
        seq.gyro[5, 0] = np.nan
        return seq
    return validate(seq, where=seq.name)
