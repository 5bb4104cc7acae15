"""Phones of simulated people: a documented table of phone models, one drawn per person.

Real pedestrian datasets mix phones, and the phones differ where inertial odometry feels it:
the Nexus 5 of the Tyrex set clips its accelerometer at +-2 g per axis (a quarter of the
samples when running with it in hand), the iPhone 5 at +-8 g; iPhones log at 100 Hz with
jittery timestamps, Android phones at 200 Hz; two units of one model do not have the same
noise. A simulated set with one phone teaches a network one sensor. A *fleet* names a table
of :class:`PhoneModel` rows; ``--imu phones`` (the pedestrian default) draws one row per
simulated person, with the row's weight, then a unit of it:

* the row's IMU preset (``sim/imu.py``, figures and sources in ``docs/imu_presets.md``) gives
  rate, ranges, resolution, timestamp jitter and the datasheet noise; the EKF's priors follow
  that preset (``meta["imu"]``), as they follow a real recording's phone;
* the unit's noise grade, a log-normal factor (median 1, :data:`UNIT_GRADE_SIGMA`, clipped to
  :data:`UNIT_GRADE_LIMITS`) on every noise density, bias instability and bias random walk:
  unit-to-unit spread that the filter is not told about, as with a real phone.

The draw uses its own generator (:data:`PHONE_STREAM` and the sequence seed), so the motion
and the random draws behind the sensor errors do not depend on which phone it got, and the
error-free twin of a sequence (``error_free:phones``) gets the same phone model.
``docs/imu_presets.md`` shows :data:`FLEETS` (``python docs/make_imu_presets.py`` writes it).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from .imu import ERROR_FREE_PREFIX, G_UNIT, PRESETS, ImuSpec, error_free, get_preset

UNIT_GRADE_SIGMA = 0.25
"""Log-normal sigma of a unit's noise grade: one unit in three is more than ~25 % off its
datasheet's typical noise, as consumer datasheets' typical-to-maximum spreads suggest."""

UNIT_GRADE_LIMITS = (0.6, 1.7)
"""Clip of the grade: a unit outside it would fail the maker's final test."""

PHONE_STREAM = 0x70686F6E
"""First entropy word of the phone draw's generator (the second is the sequence seed)."""

GRADED_FIELDS = ("gyro_noise_density", "gyro_bias_instability", "gyro_bias_random_walk",
                 "accel_noise_density", "accel_bias_instability", "accel_bias_random_walk")
"""ImuSpec fields the unit's noise grade scales."""


@dataclass(frozen=True)
class PhoneModel:
    """One row of a fleet: a phone model, the preset whose figures it shares, its share."""

    name: str
    preset: str
    weight: float
    why: str


FLEETS: dict[str, tuple[PhoneModel, ...]] = {
    "phones": (
        PhoneModel("nexus5", "phone_2g", 0.25,
                   "Tyrex's Android phone: ~200 Hz, accelerometer clipped at +-2 g per axis (seen in the shared recordings)"),
        PhoneModel("iphone4s", "phone_2g_100hz", 0.25,
                   "Tyrex's older iPhone: 100 Hz, jittery iOS timestamps, +-2 g like earlier iPhones' accelerometers"),
        PhoneModel("iphone5", "phone", 0.25,
                   "Tyrex's newer iPhone: 100 Hz, jittery iOS timestamps, +-8 g (seen in the shared recordings)"),
        PhoneModel("android_8g", "phone_8g_200hz", 0.25,
                   "a recent Android phone as in RoNIN's collection: 200 Hz, +-8 g, BMI160/LSM6DS3-class noise"),
    ),
}
"""Fleet name -> its phone models. ``phones``: the three phones of the Tyrex set (3 subjects x
3 phones, equal shares) and a recent Android phone, so both +-2 g and +-8 g accelerometers,
both 100 and 200 Hz, and both timestamp behaviours appear in every simulated set of a few
dozen people."""


def fleet_name(imu: str) -> str | None:
    """The fleet ``imu`` names (``error_free:`` prefix allowed), or None for a preset or file."""
    key = str(imu).lower()
    key = key.removeprefix(ERROR_FREE_PREFIX)
    return key if key in FLEETS else None


def check_fleets() -> None:
    """Every row names a known preset with a positive weight (ConfigError otherwise)."""
    for fleet, rows in FLEETS.items():
        for row in rows:
            if row.preset not in PRESETS:
                raise ConfigError(f"phone fleet {fleet!r}: model {row.name!r}: field 'preset' {row.preset!r} is not an IMU preset")
            if not (row.weight > 0 and math.isfinite(row.weight)):
                raise ConfigError(f"phone fleet {fleet!r}: model {row.name!r}: field 'weight' must be positive, got {row.weight!r}")


def graded(spec: ImuSpec, grade: float) -> ImuSpec:
    """``spec`` with its noise and bias-stability figures scaled by ``grade`` (its name kept)."""
    return dataclasses.replace(spec, **{f: getattr(spec, f) * grade for f in GRADED_FIELDS})


def draw_phone(fleet: str, seed: int) -> tuple[PhoneModel, float]:
    """(the model, the unit's noise grade) of the person simulated with ``seed``."""
    rows = FLEETS[fleet]
    rng = np.random.default_rng([PHONE_STREAM, int(seed) & 0xFFFFFFFFFFFFFFFF])
    weights = np.array([r.weight for r in rows], dtype=float)
    row = rows[int(rng.choice(len(rows), p=weights / weights.sum()))]
    grade = float(np.clip(math.exp(UNIT_GRADE_SIGMA * rng.standard_normal()), *UNIT_GRADE_LIMITS))
    return row, grade


def resolve_imu(imu: str, seed: int) -> tuple[ImuSpec, dict]:
    """The IMU of the sequence with ``seed``: a preset or TOML file as :func:`~.imu.get_preset`
    reads it, or one unit drawn from a fleet. Also returns what to record in its metadata."""
    fleet = fleet_name(imu)
    if fleet is None:
        return get_preset(imu), {}
    row, grade = draw_phone(fleet, seed)
    spec = graded(PRESETS[row.preset], grade)
    if str(imu).lower().startswith(ERROR_FREE_PREFIX):
        spec = error_free(spec)
    return spec, {"imu_fleet": fleet, "phone_model": row.name, "imu_unit_grade": round(grade, 6)}


def describe(imu: str) -> dict:
    """JSON-safe figures of ``imu`` for a dataset's generation record: a preset's fields, or a
    fleet's rows with each preset's fields (so editing the table changes the fingerprint)."""
    fleet = fleet_name(imu)
    if fleet is None:
        return _spec_dict(get_preset(imu))
    return {
        "fleet": fleet,
        "unit_grade_sigma": UNIT_GRADE_SIGMA,
        "unit_grade_limits": list(UNIT_GRADE_LIMITS),
        "models": [{"name": r.name, "preset": r.preset, "weight": r.weight, "spec": _spec_dict(PRESETS[r.preset])}
                   for r in FLEETS[fleet]],
    }


def _spec_dict(spec: ImuSpec) -> dict:
    d = dataclasses.asdict(spec)
    return {k: (str(v) if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


def fleet_table_markdown() -> str:
    """One table per fleet: model, preset, share, rate, accelerometer range, jitter, why."""
    lines = []
    for fleet, rows in FLEETS.items():
        total = sum(r.weight for r in rows)
        lines += [f"### `{fleet}`", "",
                  "| model | preset | share | rate (Hz) | accel range (+- g) | timestamp jitter (ms) | why |",
                  "|---|---|---:|---:|---:|---:|---|"]
        for r in rows:
            s = PRESETS[r.preset]
            lines.append(f"| {r.name} | `{r.preset}` | {r.weight / total:.0%} | {s.rate_hz:.0f} | "
                         f"{s.accel_range / G_UNIT:.0f} | {s.timestamp_jitter * 1e3:.3g} | {r.why} |")
        lines.append("")
    return "\n".join(lines)


check_fleets()
