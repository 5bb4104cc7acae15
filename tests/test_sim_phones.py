"""Phone fleets: one documented phone model per simulated person (issue 15 item 2)."""

from __future__ import annotations

import collections
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from xionet_sim.errors import ConfigError
from xionet_sim.eval.pipeline import ekf_config_for, imu_preset_of
from xionet_sim.filter.priors import config_for_imu
from xionet_sim.sim import phones
from xionet_sim.sim.generate import DEFAULT_IMU, GenerateConfig, fingerprint, generation_params
from xionet_sim.sim.imu import G_UNIT, PRESETS
from xionet_sim.sim.pedestrian import simulate_sequence

ROOT = Path(__file__).resolve().parents[1]


def _seed_of(model: str) -> int:
    return next(s for s in range(1000) if phones.draw_phone("phones", s)[0].name == model)


def test_every_model_is_drawn_with_its_share_and_grades_stay_in_their_limits():
    draws = [phones.draw_phone("phones", s) for s in range(4000)]
    counts = collections.Counter(row.name for row, _ in draws)
    total = sum(r.weight for r in phones.FLEETS["phones"])
    for row in phones.FLEETS["phones"]:
        assert counts[row.name] / 4000 == pytest.approx(row.weight / total, abs=0.03), row.name
    grades = np.array([g for _, g in draws])
    lo, hi = phones.UNIT_GRADE_LIMITS
    assert grades.min() >= lo and grades.max() <= hi
    assert np.median(grades) == pytest.approx(1.0, abs=0.03)
    assert np.std(np.log(grades)) == pytest.approx(phones.UNIT_GRADE_SIGMA, rel=0.15)
    assert phones.draw_phone("phones", 17) == phones.draw_phone("phones", 17)


def test_a_unit_is_its_preset_with_scaled_noise_and_the_twin_gets_the_same_phone():
    seed = _seed_of("nexus5")
    spec, info = phones.resolve_imu("phones", seed)
    base = PRESETS["phone_2g"]
    grade = info["imu_unit_grade"]
    assert info["phone_model"] == "nexus5" and info["imu_fleet"] == "phones" and spec.name == "phone_2g"
    assert spec.gyro_noise_density == pytest.approx(base.gyro_noise_density * grade)
    assert spec.accel_bias_instability == pytest.approx(base.accel_bias_instability * grade)
    assert spec.accel_range == base.accel_range and spec.rate_hz == base.rate_hz
    assert spec.gyro_turn_on_bias == base.gyro_turn_on_bias  # a drawn constant already
    twin, twin_info = phones.resolve_imu("error_free:phones", seed)
    assert twin_info["phone_model"] == "nexus5"
    assert twin.rate_hz == base.rate_hz and twin.gyro_noise_density == 0 and twin.accel_range == float("inf")
    assert phones.resolve_imu("mems", seed) == (PRESETS["mems"], {})


def test_a_simulated_person_carries_the_drawn_phone_and_the_filter_follows_its_preset():
    seed = _seed_of("nexus5")
    seq = simulate_sequence("pedestrian", 12.0, seed, "phones")
    assert seq.meta["phone_model"] == "nexus5" and seq.meta["imu"] == "phone_2g"
    assert seq.meta["device"] == "simulated phone (nexus5)"
    resolution = PRESETS["phone_2g"].accel_resolution
    assert np.abs(seq.accel).max() <= 2 * G_UNIT + resolution + 1e-9  # the Nexus 5 clips at +-2 g
    assert imu_preset_of(seq) == "phone_2g"
    assert ekf_config_for(seq).init_sigma_accel_bias == config_for_imu(PRESETS["phone_2g"]).init_sigma_accel_bias
    # the draw has its own generator: the person and the motion do not depend on the phone
    same = simulate_sequence("pedestrian", 12.0, seed, "phone_2g")
    np.testing.assert_array_equal(seq.gt_p, same.gt_p)
    assert seq.meta["walker"] == same.meta["walker"]


def test_generation_records_the_fleet_and_its_fingerprint_follows_the_table(monkeypatch):
    assert DEFAULT_IMU["pedestrian"] == "phones"
    cfg = GenerateConfig(platform="pedestrian", sequences=2, duration=10.0, out="unused")
    params = generation_params(cfg)
    assert params["imu"] == "phones"
    spec = params["imu_spec"]
    assert spec["fleet"] == "phones" and [m["name"] for m in spec["models"]] == [r.name for r in phones.FLEETS["phones"]]
    assert spec["models"][0]["spec"]["accel_range"] == pytest.approx(2 * G_UNIT)
    before = fingerprint(params)
    rows = list(phones.FLEETS["phones"])
    rows[0] = dataclasses.replace(rows[0], weight=0.5)
    monkeypatch.setitem(phones.FLEETS, "phones", tuple(rows))
    assert fingerprint(generation_params(cfg)) != before
    # a preset's record is the preset's fields, as before fleets existed
    preset = generation_params(GenerateConfig(platform="go2", sequences=2, duration=10.0, out="unused", imu="mems"))
    assert preset["imu_spec"]["name"] == "mems" and preset["imu_spec"]["gyro_range"] == pytest.approx(PRESETS["mems"].gyro_range)


def test_a_fleet_row_naming_an_unknown_preset_is_refused(monkeypatch):
    monkeypatch.setitem(phones.FLEETS, "bad", (phones.PhoneModel("x", "no_such_preset", 1.0, "test"),))
    with pytest.raises(ConfigError, match="fleet 'bad': model 'x': field 'preset'"):
        phones.check_fleets()


def test_docs_show_the_fleet_table():
    doc = (ROOT / "docs" / "imu_presets.md").read_text()
    assert phones.fleet_table_markdown() in doc, "docs/imu_presets.md is stale: regenerate with python docs/make_imu_presets.py"


def test_quadruped_sequences_get_their_own_presets_priors():
    from xionet_sim.sim.quadruped import simulate_sequence as simulate_robot

    seq = simulate_robot("anymal", 2.0, 5, "tactical", {})
    assert seq.meta["imu"] == "tactical"
    assert imu_preset_of(seq) == "tactical"  # not the robot's generic "mems" device entry
