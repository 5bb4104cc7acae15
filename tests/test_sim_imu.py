"""IMU error model and Allan deviation: recovered noise figures, filtering, decimation, limits."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from xionet_sim.errors import ConfigError, SimulationError
from xionet_sim.sim.allan import (
    BIAS_INSTABILITY_FACTOR,
    allan_deviation,
    fit_noise_parameters,
    gauss_markov_adev,
    model_adev,
)
from xionet_sim.sim.imu import (
    GM_RATIO,
    GM_TERMS,
    PRESETS,
    ImuModel,
    ImuSpec,
    get_preset,
    gm_sigma,
    imu_table_markdown,
)

G = 9.81
EDGE_S = 0.06  # s at each end of a record where the anti-alias filter's end effects live
ROOT = Path(__file__).resolve().parents[1]


def static_input(duration_s: float, rate_hz: float):
    n = round(duration_s * rate_hz)
    t = np.arange(n) / rate_hz
    gyro = np.zeros((n, 3))
    accel = np.tile([0.0, 0.0, G], (n, 1))
    return t, gyro, accel


# ---- Allan deviation ---------------------------------------------------------------------

def naive_allan(x: np.ndarray, rate: float, m: int) -> float:
    """Textbook overlapping Allan deviation from cluster means (IEEE 952 eq. C.2 form)."""
    n = x.shape[0]
    means = np.array([x[k:k + m].mean() for k in range(n - m + 1)])
    diffs = means[m:] - means[:-m]
    return float(np.sqrt(0.5 * np.mean(diffs**2)))


def test_allan_matches_naive_cluster_means():
    rng = np.random.default_rng(1)
    x = np.cumsum(rng.standard_normal(600)) * 0.01 + rng.standard_normal(600)
    taus, adev = allan_deviation(x, 50.0, taus=np.array([1, 3, 10, 40, 150]) / 50.0)
    for tau, a in zip(taus, adev):
        assert a == pytest.approx(naive_allan(x, 50.0, round(tau * 50)), rel=1e-10)


def test_allan_of_white_noise_follows_minus_half_slope():
    rng = np.random.default_rng(2)
    rate, density = 100.0, 0.02
    x = density * np.sqrt(rate) * rng.standard_normal((200_000, 2))
    taus, adev = allan_deviation(x, rate)
    assert adev.shape == (taus.size, 2)
    mid = (taus > 0.05) & (taus < 10)
    np.testing.assert_allclose(adev[mid], np.repeat(density / np.sqrt(taus[mid, None]), 2, axis=1), rtol=0.12)
    fit = fit_noise_parameters(taus, adev[:, 0])
    assert fit["noise_density"] == pytest.approx(density, rel=0.03)


def test_fit_reads_asymptotes_of_a_model_curve():
    """Closed-form curve with known N, floor and K: the read-off returns them."""
    taus = np.logspace(-2, 8, 300)
    n, k, floor = 1e-3, 1e-7, 2e-5
    adev = np.sqrt(n**2 / taus + floor**2 + k**2 * taus / 3)
    fit = fit_noise_parameters(taus, adev)
    assert fit["noise_density"] == pytest.approx(n, rel=0.02)
    assert fit["random_walk"] == pytest.approx(k, rel=0.05)
    # at the minimum white and walk add 2 N K / sqrt(3) to the floor's variance
    expected_min = np.sqrt(floor**2 + 2 * n * k / np.sqrt(3))
    assert fit["bias_instability"] == pytest.approx(expected_min / BIAS_INSTABILITY_FACTOR, rel=0.01)


def test_allan_rejects_bad_input():
    with pytest.raises(SimulationError, match="taus"):
        allan_deviation(np.zeros(10), 10.0, taus=np.array([1.0]))
    with pytest.raises(SimulationError, match="rate_hz"):
        allan_deviation(np.zeros(10), 0.0)


# ---- preset noise figures recovered from long static records ----------------------------

# Static-record length per preset: about 60 x the floor's averaging time of the slowest triad,
# simulated at a low rate (the error processes are continuous-time, so any grid samples them).
ALLAN_HOURS = {"tactical": 70.0, "mems": 80.0, "phone": 20.0}
ALLAN_RATE_HZ = 2.0


@pytest.mark.parametrize("preset", sorted(ALLAN_HOURS))
def test_allan_recovers_preset_noise_density_and_bias_instability(preset):
    spec = get_preset(preset)
    model = ImuModel(spec, np.random.default_rng(7))
    m = int(ALLAN_HOURS[preset] * 3600 * ALLAN_RATE_HZ)
    errors = model.errors(m, ALLAN_RATE_HZ)
    for kind in ("gyro", "accel"):
        x = errors[f"{kind}_bias"] + errors[f"{kind}_noise"]
        taus, adev = allan_deviation(x, ALLAN_RATE_HZ)
        pooled = np.sqrt(np.mean(adev**2, axis=1))  # three independent axes, same spec
        fit = fit_noise_parameters(taus, pooled)
        assert fit["noise_density"] == pytest.approx(getattr(spec, f"{kind}_noise_density"), rel=0.2), kind
        assert fit["bias_instability"] == pytest.approx(getattr(spec, f"{kind}_bias_instability"), rel=0.2), kind
        # and the whole simulated curve follows the closed-form model of the processes
        sig = gm_sigma(getattr(spec, f"{kind}_bias_instability"))
        tau_long = getattr(spec, f"{kind}_bias_correlation_time")
        avar = model_adev(taus, getattr(spec, f"{kind}_noise_density"), 0.0, 1.0, getattr(spec, f"{kind}_bias_random_walk")) ** 2
        avar = avar + sum(gauss_markov_adev(taus, sig, tau_long / GM_RATIO**j) ** 2 for j in range(GM_TERMS))
        enough = taus < taus[-1] / 10  # where the estimate still averages >= 90 clusters
        np.testing.assert_allclose(pooled[enough], np.sqrt(avar[enough]), rtol=0.2)


def test_measure_white_noise_at_native_rate():
    """End to end through measure(): filter, decimate, errors; noise density read at tau = 1 s."""
    spec = get_preset("phone")
    t, gyro, accel = static_input(1200.0, 400.0)
    reading = ImuModel(spec, np.random.default_rng(3)).measure(t, gyro, accel)
    assert reading.gyro.shape == (120_000, 3)
    for kind in ("gyro", "accel"):
        _taus, adev = allan_deviation(getattr(reading, kind), spec.rate_hz, taus=np.array([0.1, 1.0]))
        assert np.sqrt(np.mean(adev[1] ** 2)) == pytest.approx(getattr(spec, f"{kind}_noise_density"), rel=0.1)


# ---- deterministic behaviour of the signal chain ----------------------------------------

def test_ideal_preset_at_rest_reads_the_input_exactly():
    t, gyro, accel = static_input(3.0, 1000.0)
    accel[:] = [0.3, -0.2, G]
    reading = ImuModel(get_preset("ideal"), np.random.default_rng(0)).measure(t, gyro, accel)
    assert reading.accel.shape == (600, 3)
    np.testing.assert_array_equal(reading.accel, accel[reading.index])
    np.testing.assert_array_equal(reading.gyro, 0.0)
    np.testing.assert_array_equal(reading.t, t[::5])


def test_decimation_index_maps_to_true_instants():
    """A 1 Hz signal comes out equal to the input at t[index]: no delay, right samples."""
    for phys, spec_rate, q in ((1000.0, 200.0, 5), (1000.0, 100.0, 10), (400.0, 200.0, 2), (400.0, 100.0, 4)):
        t = np.arange(int(4 * phys)) / phys
        gyro = np.stack([np.sin(2 * np.pi * t), np.cos(2 * np.pi * 0.5 * t), t / 4], axis=1)
        spec = dataclasses.replace(get_preset("ideal"), rate_hz=spec_rate)
        reading = ImuModel(spec, np.random.default_rng(0)).measure(t, gyro, np.tile([0, 0, G], (t.size, 1)))
        np.testing.assert_array_equal(reading.index, np.arange(0, t.size, q))
        np.testing.assert_array_equal(reading.truth["t_true"], t[reading.index])
        # one physics step of delay would be an error of 2 pi / phys ~ 6e-3 rad/s at 1000 Hz
        np.testing.assert_allclose(reading.gyro, gyro[reading.index], atol=2e-4)


def test_antialias_attenuates_300hz_vibration_by_40db():
    """300 Hz would alias to 100 Hz and 330 Hz to 70 Hz in the 200 Hz output; both must go.

    (A phase offset matters: sin(2 pi 300 t) sampled at 200 Hz hits only its zero crossings.)
    The first and last EDGE_S keep some vibration: the odd-symmetric padding pins the end
    samples (documented in imu._antialias), so the interior is measured.
    """
    phys = 1000.0
    t = np.arange(int(5 * phys)) / phys
    vib = np.sin(2 * np.pi * 300.0 * t + 1.0)
    vib2 = 0.5 * np.sin(2 * np.pi * 330.0 * t)
    slow = np.sin(2 * np.pi * 10.0 * t)
    accel = np.stack([vib, slow, G + vib2], axis=1)
    reading = ImuModel(get_preset("ideal"), np.random.default_rng(0)).measure(t, np.zeros((t.size, 3)), accel)
    inner = (reading.t > EDGE_S) & (reading.t < t[-1] - EDGE_S)
    for out, ref in ((reading.accel[:, 0], vib), (reading.accel[:, 2] - G, vib2)):
        rms_in = np.sqrt(np.mean(ref**2))
        rms_out = np.sqrt(np.mean(out[inner] ** 2))
        assert 20 * np.log10(rms_out / rms_in) < -40.0
    # plain decimation would keep them at full strength
    assert np.sqrt(np.mean(vib[reading.index] ** 2)) > 0.5
    # while the 10 Hz pass band is kept (gain within 1 %)
    np.testing.assert_allclose(reading.accel[:, 1], slow[reading.index], atol=0.01)


def test_saturation_and_quantisation():
    spec = dataclasses.replace(
        get_preset("ideal"), accel_range=2 * G, accel_resolution=0.01, gyro_range=1.0, gyro_resolution=1e-3
    )
    t = np.arange(2000) / 1000.0
    accel = np.tile([0.0, 30.0, -30.0], (t.size, 1)) + np.linspace(0, 0.5, t.size)[:, None] * [1, 0, 0]
    gyro = np.tile([0.12345, 5.0, -5.0], (t.size, 1))
    reading = ImuModel(spec, np.random.default_rng(0)).measure(t, gyro, accel)
    assert np.all(np.abs(reading.accel) <= 2 * G + 0.005)
    np.testing.assert_allclose(reading.accel[:, 1], 2 * G, atol=0.005)
    np.testing.assert_allclose(reading.gyro[:, 1:], [[1.0, -1.0]] * len(reading.t))
    steps = reading.accel[:, 0] / 0.01
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)
    assert np.max(np.abs(reading.accel[:, 0] - reading.truth["accel_ideal"][:, 0])) <= 0.005 + 1e-12
    np.testing.assert_allclose(reading.gyro[:, 0], 0.123, atol=1e-12)


def test_scale_misalignment_and_turn_on_bias_are_applied_as_drawn():
    spec = dataclasses.replace(get_preset("ideal"), gyro_scale_factor=0.01, gyro_misalignment=0.005, gyro_turn_on_bias=0.02,
                               accel_turn_on_bias=0.1)
    t = np.arange(4000) / 1000.0
    gyro = np.stack([np.sin(t), np.cos(t), 0.5 + 0 * t], axis=1)
    reading = ImuModel(spec, np.random.default_rng(5)).measure(t, gyro, np.tile([0, 0, G], (t.size, 1)))
    mat = reading.truth["gyro_matrix"]
    assert not np.allclose(mat, np.eye(3))
    assert np.all(np.diag(mat - np.eye(3)) != 0) and mat[0, 1] != 0
    expected = reading.truth["gyro_ideal"] @ mat.T + reading.truth["gyro_turn_on"]
    np.testing.assert_allclose(reading.gyro, expected, atol=1e-12)
    np.testing.assert_allclose(reading.truth["gyro_bias"], np.tile(reading.truth["gyro_turn_on"], (len(reading.t), 1)))
    np.testing.assert_allclose(reading.accel - [0, 0, G], np.tile(reading.truth["accel_turn_on"], (len(reading.t), 1)), atol=1e-12)


def test_timestamp_jitter_statistics_and_monotonic_time():
    spec = get_preset("phone")
    t, gyro, accel = static_input(600.0, 200.0)
    reading = ImuModel(spec, np.random.default_rng(4)).measure(t, gyro, accel)
    offset = reading.t - reading.truth["t_true"]
    assert np.std(offset) == pytest.approx(spec.timestamp_jitter, rel=0.05)
    assert np.all(np.diff(reading.t) > 0)


def test_bias_processes_continue_across_calls():
    spec = dataclasses.replace(get_preset("ideal"), gyro_bias_random_walk=1e-3)
    model = ImuModel(spec, np.random.default_rng(6))
    t, gyro, accel = static_input(10.0, 1000.0)
    first = model.measure(t, gyro, accel)
    second = model.measure(t + 10.0, gyro, accel)
    jump = second.truth["gyro_bias"][0] - first.truth["gyro_bias"][-1]
    spread = np.abs(first.truth["gyro_bias"][-1] - first.truth["gyro_bias"][0])
    assert np.all(np.abs(jump) < 10 * 1e-3 * np.sqrt(1 / 200.0))  # one step of the walk, not a restart
    assert np.any(spread > np.abs(jump))


def test_same_seed_same_bytes_and_different_seed_differs():
    t, gyro, accel = static_input(5.0, 1000.0)
    gyro[:, 2] = np.sin(3 * t)
    runs = [ImuModel(get_preset("mems"), np.random.default_rng(s)).measure(t, gyro, accel) for s in (11, 11, 12)]
    for field in ("t", "gyro", "accel", "index"):
        assert getattr(runs[0], field).tobytes() == getattr(runs[1], field).tobytes()
    assert runs[0].gyro.tobytes() != runs[2].gyro.tobytes()


def test_rate_ratio_must_be_an_integer_and_time_uniform():
    model = ImuModel(get_preset("mems"), np.random.default_rng(0))
    t, gyro, accel = static_input(1.0, 300.0)
    with pytest.raises(SimulationError, match="integer multiple"):
        model.measure(t, gyro, accel)
    t, gyro, accel = static_input(1.0, 1000.0)
    t[500:] += 0.0004
    with pytest.raises(SimulationError, match="uniform"):
        model.measure(t, gyro, accel)
    with pytest.raises(SimulationError, match="accel"):
        model.measure(t[:10], gyro[:10], accel[:9])


# ---- presets and their documentation ----------------------------------------------------

def test_presets_aliases_and_errors(tmp_path):
    assert get_preset("HG4930") is PRESETS["tactical"] and get_preset("bmi088") is PRESETS["mems"]
    assert get_preset("iphone").rate_hz == 100.0 and get_preset("tactical").rate_hz == 100.0
    assert get_preset("mems").rate_hz == 200.0 and get_preset("ideal").gyro_noise_density == 0.0
    assert get_preset("nexus5").accel_range == pytest.approx(2 * 9.80665)
    with pytest.raises(ConfigError, match="known presets: .*tactical"):
        get_preset("navigation-grade")
    toml = tmp_path / "my_imu.toml"
    toml.write_text('[imu]\nname = "custom"\nrate_hz = 200\ngyro_noise_density = 1e-4\naccel_range = inf\n')
    assert get_preset(str(toml)).gyro_noise_density == 1e-4
    with pytest.raises(ConfigError, match="gyro_noise_density"):
        ImuSpec(name="bad", rate_hz=100.0, gyro_noise_density=-1.0)
    with pytest.raises(ConfigError, match="anti_alias_cutoff_hz"):
        ImuSpec(name="bad", rate_hz=100.0, anti_alias_cutoff_hz=60.0)


def test_datasheet_figures_in_design_ranges():
    deg = np.pi / 180
    tac = get_preset("tactical")
    assert tac.gyro_bias_instability * 3600 / deg == pytest.approx(0.25)
    assert tac.gyro_noise_density * 60 / deg == pytest.approx(0.04)
    for name in ("mems", "phone"):
        s = get_preset(name)
        assert 0.004 <= s.gyro_noise_density / deg <= 0.015
        assert 100e-6 <= s.accel_noise_density / 9.80665 <= 200e-6
        assert s.gyro_turn_on_bias > 10 * s.gyro_bias_instability


def test_docs_table_is_generated_from_the_presets():
    table = imu_table_markdown()
    assert "| gyro bias instability (deg/h) | 0 | 0.25 |" in table
    doc = (ROOT / "docs" / "imu_presets.md").read_text()
    assert table in doc, "docs/imu_presets.md is stale: regenerate with python docs/make_imu_presets.py"


def test_error_free_copy_keeps_rate_and_filter_and_drops_every_error():
    for name in ("phone", "mems", "tactical"):
        spec, free = get_preset(name), get_preset(f"error_free:{name}")
        assert free.rate_hz == spec.rate_hz and free.cutoff_hz == spec.cutoff_hz
        zero = [f.name for f in dataclasses.fields(ImuSpec) if f.name not in ("name", "rate_hz", "anti_alias_cutoff_hz")
                and f.type in ("float", float)]
        assert zero and all(getattr(free, f) in (0.0, math.inf) or f.endswith("correlation_time") for f in zero)
    with pytest.raises(ConfigError, match="known presets"):
        get_preset("error_free:navigation-grade")


def test_error_free_twin_is_the_same_motion_without_the_sensor_errors():
    """Rung (a0) of the oracle ladder reruns a generated sequence with an error-free sensor:
    same seed, same motion (ground truth equal up to the sampling instants, which the sensor's
    timestamp jitter moved), and the IMU equal to the ideal preset's (mems and ideal share rate
    and anti-alias filter)."""
    from xionet_sim.sim.generate import SIMULATORS, error_free_twin
    from xionet_sim.sim.quadruped import simulate_sequence

    seq = simulate_sequence("go2", 3.0, 11, "mems")
    seq = seq.replace(source={"kind": "simulation", "seed": 11, "simulator": SIMULATORS["go2"]})
    twin = error_free_twin(seq, "go2", 3.0, "mems")
    ideal = simulate_sequence("go2", 3.0, 11, "ideal")
    assert twin.name == seq.name and np.allclose(twin.gt_p, seq.gt_p, atol=1e-4) and np.allclose(twin.gt_q, seq.gt_q, atol=1e-4)
    assert np.array_equal(twin.gt_p, ideal.gt_p)
    assert np.array_equal(twin.gyro, ideal.gyro) and np.array_equal(twin.accel, ideal.accel)
    assert np.abs(twin.gyro - seq.gyro).max() > 1e-3  # the mems errors were there
    with pytest.raises(SimulationError, match="no simulation seed"):
        error_free_twin(seq.replace(source={}), "go2", 3.0, "mems")
