"""Simulated people who vary like people: stride-to-stride variability, running dynamics,
AR use (standing and turning), physiological hand tremor."""

from __future__ import annotations

import numpy as np
import pytest

from xionet_sim.eval.realism import spectral_peak
from xionet_sim.sim.pedestrian import PedestrianOptions, plan_scenario, simulate_motion, simulate_sequence
from xionet_sim.sim.walker import Command, Walker, WalkerParams, running_vertical_coeffs

RATE = 400.0


WALK_RATE = 200.0
"""The walker alone (no MuJoCo replay) runs at 200 Hz here: fast, and exact at any rate."""


def _walk(placement, seconds, cmd, seed=0, **overrides):
    params = WalkerParams.draw(np.random.default_rng(seed), **overrides)
    w = Walker(params, np.random.default_rng(seed + 1), WALK_RATE, placement=placement)
    chunks = [w.advance(100, cmd) for _ in range(int(seconds * WALK_RATE / 100))]
    return params, w, chunks


def _step_intervals(chunks, after_s=5.0):
    t = np.array([s[0] for c in chunks for s in c.steps])
    return np.diff(t[t > after_s])


def test_stride_time_varies_a_few_percent_and_not_without_it():
    params, _, chunks = _walk("front_pocket", 50.0, Command(1.3, 0.0), seed=3)
    dt = _step_intervals(chunks)
    cv = np.std(dt) / np.mean(dt)
    assert 0.01 < cv < 0.05, cv  # Hausdorff et al. 1996: 1.5-3 % (plus the slow speed drift)
    assert 0.015 <= params.stride_cv <= 0.03
    _, _, steady = _walk("front_pocket", 15.0, Command(1.3, 0.0), seed=3, stride_cv=0.0, speed_drift=0.0)
    d0 = _step_intervals(steady)
    assert np.std(d0) / np.mean(d0) < 0.002


def test_running_cadence_and_spring_mass_vertical_force():
    params, w, chunks = _walk("running_pocket", 12.0, Command(1.8, 0.0), seed=2)
    f_step = 1.0 / np.median(_step_intervals(chunks, 4.0))
    assert 2.55 <= f_step <= 3.05, f_step  # 153-183 steps/min at 1.8 m/s (Heiderscheit et al. 2011)
    iz = w.humanoid.qindex("root_z")
    zdd = np.concatenate([c.qacc[:, iz] for c in chunks])[int(5 * WALK_RATE):]
    force = 9.81 + zdd  # the trunk's vertical specific force
    assert np.mean(force) == pytest.approx(9.81, abs=0.3)  # one body weight on average
    peak_bw = np.pi / (2.0 * params.run_contact_fraction)  # Morin et al. 2005
    assert 2.1 <= peak_bw <= 2.7
    assert np.percentile(force, 99) / 9.81 > 0.85 * peak_bw
    assert np.percentile(force, 2) < 2.5  # flight: nearly weightless
    # the Fourier profile alone: mean 1 g, peak pi / (2 d) g
    c = running_vertical_coeffs(0.65, 2.8)
    theta = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    w_ = 2 * np.pi * 2.8
    acc = sum(-(h * w_) ** 2 * (c[2 * h - 1] * np.cos(h * theta) + c[2 * h] * np.sin(h * theta)) for h in range(1, (len(c) - 1) // 2 + 1))
    assert (9.81 + acc).max() / 9.81 == pytest.approx(np.pi / 1.3, rel=0.06)
    assert np.argmax(acc) < len(theta) * 0.65  # the force peaks during contact


def test_running_in_hand_sequence_peaks_at_step_frequency():
    seq = simulate_sequence("pedestrian", 24.0, 7, "nexus5",
                            {"scenario": "straight", "placement": "running_hand", "lead_in_s": 2.0, "lead_out_s": 0.0})
    run = seq.t > 5.0
    acc = np.linalg.norm(seq.accel[run], axis=1)[::2]  # 100 Hz
    assert 2.5 <= spectral_peak(acc, 100.0) <= 3.05  # the step, not the 1.4 Hz arm swing
    assert 19.0 <= np.percentile(acc, 95) <= 32.0
    assert np.abs(seq.accel).max() <= 2 * 9.80665 + 1e-6  # the Nexus 5 clips each axis at 2 g


def test_ar_use_is_mostly_standing_and_turning():
    params = WalkerParams.draw(np.random.default_rng(0))
    opt = PedestrianOptions(scenario="room", placement="ar", placement_changes=0)
    plan = plan_scenario(opt, params, 120.0, np.random.default_rng(1))
    t = np.arange(0.0, 120.0, 0.1)
    seg_t = np.array([s.t for s in plan.segments])
    cmds = [plan.segments[int(np.searchsorted(seg_t, x, side="right") - 1)].command for x in t]
    speed = np.array([c.speed for c in cmds])
    turn = np.array([c.turn_rate for c in cmds])
    assert np.mean(speed == 0.0) > 0.55 and np.median(speed) < 0.2
    assert np.mean((speed == 0.0) & (np.abs(turn) > 0.2)) > 0.2  # turning on the spot
    assert 0.0 < np.mean(speed > 0.0) < 0.45 and speed.max() <= 0.6  # a few slow steps
    walk = plan_scenario(PedestrianOptions(scenario="room", placement="texting", placement_changes=0), params, 120.0,
                         np.random.default_rng(1))
    assert np.mean([s.command.speed > 0.5 for s in walk.segments]) > 0.8


def _standing_hand_gyro(seed, **walker):
    params = WalkerParams.draw(np.random.default_rng(seed), fidget_rad=0.0, **walker)
    opt = PedestrianOptions(scenario="straight", placement="texting", placement_changes=0, lead_in_s=20.0)
    plan = plan_scenario(opt, params, 8.0, np.random.default_rng(seed + 1))
    motion, _ = simulate_motion(params, plan, 8.0, np.random.default_rng(seed + 2), RATE)
    g = motion.phone.gyro[int(2 * RATE):]
    f = np.fft.rfftfreq(g.shape[0], 1 / RATE)
    spec = np.abs(np.fft.rfft(g - g.mean(axis=0), axis=0)) ** 2
    band = (f >= 7.0) & (f <= 13.0)
    rms_band = np.sqrt(2 * spec[band].sum() / g.shape[0] ** 2)
    rms_all = np.sqrt(2 * spec[1:].sum() / g.shape[0] ** 2)
    return params, rms_band, rms_all


def test_standing_hand_shows_physiological_tremor():
    params, band, total = _standing_hand_gyro(4)
    assert 8.0 <= params.tremor_hz <= 12.0
    assert band == pytest.approx(params.tremor_radps, rel=0.5)  # RMS rate of the tremor
    assert band > 0.2 * total  # a standing hand: tremor beside the slow wobble of the grip
    _, band0, _ = _standing_hand_gyro(4, tremor_radps=0.0)
    assert band0 < 0.5 * band  # without tremor only the tail of the slow grip wobble is left there


def _slot_rates(chunks, w, slot, after_s=4.0):
    idx = [w.humanoid.qindex(f"{slot}_{j}") for j in ("rz", "ry", "rx")]
    qvel = np.concatenate([c.qvel[:, idx] for c in chunks])
    return qvel[int(after_s * WALK_RATE):]


def _band_power(x, lo, hi, rate=WALK_RATE):
    f = np.fft.rfftfreq(len(x), 1.0 / rate)
    p = np.abs(np.fft.rfft(x - x.mean(axis=0), axis=0)) ** 2
    return p[(f >= lo) & (f < hi)].sum(axis=0) / len(x) ** 2


def test_a_pocket_phone_jolts_after_each_strike_of_its_own_leg():
    """Real pocket recordings' gyros carry 10-30 times the simulated power at 3.5-20 Hz on every
    axis (the phone rocks in the fabric at each foot strike); the walker's jolts put it there, on
    all three axes, and mostly after the strikes of the leg the pocket lies on."""
    cmd = Command(3.0, 0.0, running=True)
    _, w, chunks = _walk("running_pocket", 16.0, cmd, seed=5, jolt_scale=1.0, jolt_hz=6.0)
    _, w0, still = _walk("running_pocket", 16.0, cmd, seed=5, jolt_scale=0.0, jolt_hz=6.0)
    rates, rates0 = _slot_rates(chunks, w, "front_pocket"), _slot_rates(still, w0, "front_pocket")
    hf, hf0 = _band_power(rates, 3.5, 20.0), _band_power(rates0, 3.5, 20.0)
    assert np.all(hf > 0.05) and np.all(hf > 10.0 * hf0), (hf, hf0)  # (rad/s)^2 on every slot axis
    # rocking energy in the 0.15 s after each strike: the right leg's (the pocket's) against the left's
    jolt = np.sum((rates - rates0) ** 2, axis=1)
    t = np.arange(len(jolt)) / WALK_RATE + 4.0
    strikes = [s for c in chunks for s in c.steps if s[0] > 4.5]
    energy = {0: [], 1: []}
    for t0, side in strikes:
        energy[side].append(jolt[(t >= t0) & (t < t0 + 0.15)].sum())
    ratio = np.mean(energy[0]) / np.mean(energy[1])
    assert ratio > 4.0, ratio  # 1 / JOLT_CONTRA^2 = 11 on average; the random axes spread it


def test_a_front_pocket_turns_through_a_share_of_the_hips_flexion():
    """The pocket bag hangs from the waistband: the phone turns through ``pocket_flex_share`` of the
    hip's flexion swing, not all of it (with the whole swing, the simulated running pocket's
    flexion rate at stride frequency had three times a real one's power)."""
    cmd = Command(1.3, 0.0)
    k0 = int(6.0 * WALK_RATE)  # the gait's amplitude has settled

    def rates(share):
        _, w, chunks = _walk("front_pocket", 12.0, cmd, seed=7, pocket_flex_share=share)
        col = lambda name: np.concatenate([c.qvel[:, w.humanoid.qindex(name)] for c in chunks])[k0:]
        return col("hip_flex_r"), col("front_pocket_rx")

    hip, rx_whole = rates(1.0)
    for share in (0.5, 0.8):
        hip_s, rx = rates(share)
        np.testing.assert_array_equal(hip_s, hip)  # the person moves the same
        # the slot's x hinge turns about the thigh's -y axis, the hip's flexion axis
        gain = np.dot(rx - rx_whole, hip) / np.dot(hip, hip)
        assert gain == pytest.approx(-(1.0 - share), abs=0.01), (share, gain)
