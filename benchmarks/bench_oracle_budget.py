"""Error budget of oracle rung (a): which IMU error term keeps the filter from its own sensor's path.

For each simulator with an IMU preset (``--imu``; default the suites' presets: ``mems`` on the Go2,
``phone`` on pedestrians, ``tactical`` on ANYmal; ``--imu pedestrian=phone_2g`` for one phone of the
``phones`` fleet), simulates ``--seeds`` 120 s sequences (the
generator's default "mixed" scenarios) and runs the EKF on the IMU's true displacements (1 cm
noise, the oracle ladder's rung a) with the sensor's errors removed one group at a time. Motion
and sensor errors come from independent seeded streams, so every variant of a seed is the same
motion. Prints ATE (RMS, m) per variant: mean, min-max over seeds and the ratio to the full
preset, plus divergences. ``error_free`` is rung a0 (the filter's own share).

Why it matters: a displacement expressed in the gravity-aligned frame of the filter's own yaw is
heading-invariant, so yaw (and the gyro's z bias and scale, which drive it on a level platform)
is unobservable (TLIO's four unobservable directions); whatever the gyro adds to yaw goes straight
into position as the walk goes on. The accelerometer's scale factor and misalignment, which the
filter has no states for, read as a bias that changes whenever the phone turns against gravity;
the filter takes part of it for tilt and gyro bias, and that reaches yaw too.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_oracle_budget.py [--seeds 4] [--duration 120]
        [--platforms go2,pedestrian] [--imu pedestrian=phone_2g]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import dataclasses
import math
import time

import numpy as np

from xionet_sim.config import parse_key_values
from xionet_sim.errors import SimulationError
from xionet_sim.eval.pipeline import ekf_config_for, run_oracle
from xionet_sim.sim import imu as imu_mod
from xionet_sim.sim.generate import SIMULATORS, load_simulator

BENCH_IMU = {"go2": "mems", "pedestrian": "phone", "anymal": "tactical"}
"""Default preset per platform (a preset, not a fleet: the variants replace its fields)."""

VARIANTS = {
    "full": {},
    "no_gyro_turn_on_bias": {"gyro_turn_on_bias": 0.0},
    "no_gyro_scale_misalignment": {"gyro_scale_factor": 0.0, "gyro_misalignment": 0.0},
    "no_gyro_turn_on_scale": {"gyro_turn_on_bias": 0.0, "gyro_scale_factor": 0.0, "gyro_misalignment": 0.0},
    "no_accel_scale_misalignment": {"accel_scale_factor": 0.0, "accel_misalignment": 0.0},
    "no_gyro_turn_on_accel_scale": {"gyro_turn_on_bias": 0.0, "accel_scale_factor": 0.0, "accel_misalignment": 0.0},
    "no_clipping": {"gyro_range": math.inf, "accel_range": math.inf},
    "error_free": None,
}
"""Variant -> ImuSpec fields replaced (None: ``imu.error_free``, rung a0)."""


def rung_a(platform: str, seed: int, duration: float, spec: imu_mod.ImuSpec, base: str,
           ekf: dict | None = None) -> tuple[float, bool]:
    """ATE of the EKF fed the IMU's true displacements (1 cm) on one simulated sequence whose
    IMU is ``spec``, a variant of preset ``base``; NaN where the simulation fails (reported)."""
    saved = imu_mod.PRESETS[base]
    imu_mod.PRESETS[base] = spec  # the simulators look presets up by name; the filter's priors stay the preset's
    try:
        seq = load_simulator(SIMULATORS[platform])(platform, duration, seed, base)
    except SimulationError as exc:  # a robot that falls on this seed: no sequence, for every variant alike
        print(f"  {platform} seed {seed}: {exc}", flush=True)
        return math.nan, False
    finally:
        imu_mod.PRESETS[base] = saved
    preset_meta = {**seq.meta, "imu": base} if "imu" in seq.meta else seq.meta  # priors of the preset, not the variant
    traj, res = run_oracle(seq, ekf_config_for(seq.replace(meta=preset_meta), ekf))
    e = np.linalg.norm(traj.p_est - traj.p_gt, axis=1)
    return float(np.sqrt(np.mean(e**2))), bool(res.stats.diverged)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=4, help="sequences per platform (seeds 1000, 1001, ...)")
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--platforms", default="go2,pedestrian")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--ekf", action="append", default=[], metavar="KEY=VALUE", help="EkfConfig override (repeatable)")
    ap.add_argument("--imu", action="append", default=[], metavar="PLATFORM=PRESET", help="IMU preset of a platform (repeatable)")
    args = ap.parse_args()
    ekf = parse_key_values(args.ekf, "--ekf")
    presets = {**BENCH_IMU, **{k: str(v) for k, v in parse_key_values(args.imu, "--imu").items()}}
    seeds = list(range(1000, 1000 + args.seeds))
    t0 = time.perf_counter()
    print(f"rung (a) ATE (m) over {len(seeds)} seeds {seeds[0]}-{seeds[-1]}, {args.duration:.0f} s each; EKF overrides {ekf}\n")
    print(f"{'platform':<11s} {'IMU':<6s} {'variant':<28s} {'mean':>7s} {'min':>7s} {'max':>7s} {'x full':>7s} {'div':>4s}  per seed")
    for platform in args.platforms.split(","):
        base = imu_mod.ALIASES.get(presets[platform], presets[platform])
        preset = imu_mod.get_preset(base)
        full = None
        for name in args.variants.split(","):
            change = VARIANTS[name]
            spec = imu_mod.error_free(preset) if change is None else dataclasses.replace(preset, **change)
            runs = [rung_a(platform, s, args.duration, spec, base, ekf) for s in seeds]
            ates = np.array([a for a, _ in runs])
            mean = float(np.nanmean(ates))
            full = mean if name == "full" else full
            ratio = f"{mean / full:7.2f}" if full else "      -"
            print(f"{platform:<11s} {base:<6s} {name:<28s} {mean:7.2f} {np.nanmin(ates):7.2f} "
                  f"{np.nanmax(ates):7.2f} {ratio} {sum(d for _, d in runs):4d}  {' '.join(f'{a:.2f}' for a in ates)}", flush=True)
    print(f"\n{time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
