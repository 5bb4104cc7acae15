"""EKF throughput: seconds of 200 Hz IMU processed per second of compute, on one core.

Synthesises a walk of ``--hours`` (default 1 h = 720 000 samples; analytic IMU plus consumer
MEMS noise) and times, each on one thread:

1. ``dead_reckoning``: vectorised strapdown (no covariance), the floor;
2. propagation only: ``run_filter(source=None)`` -- nominal state, covariance, clones every
   ``clone_every`` samples, no updates;
3. the full filter at the default 20 Hz updates, fed by ``GroundTruthSource`` (noisy ground
   truth: the measurement costs ~2 us, the time is the filter's; it reads no window, so none is
   built);
4. the same with the network-frame window built for every update (a source that asks for it,
   as a learned model does, and ignores it): what a network source pays, less the network;
5. the full filter at 1 Hz updates between non-overlapping windows (``clone_every =
   update_every = 200``).

The update cost is (3) minus (2), divided by the number of updates; the window cost (4) minus (3). Both wall-clock and
process (CPU) time are printed (the best of ``--repeat`` runs): on a shared machine the CPU
time is the better estimate of what one free core does. Target (issue 6): >= 1000x real time.

The filter runs its compiled kernels when numba is installed (``xionet_sim.filter.kernels``),
else its numpy path; ``--numpy`` forces the numpy path. A short warm-up run first loads (or,
on a fresh checkout, compiles and caches) the kernels; its time is printed and not counted.

``--generated PLATFORM`` also times the filter on a sequence the project's own simulator makes
(``go2``, ``anymal``, ``pedestrian``; its default IMU preset and the EKF settings
``eval.pipeline.ekf_config_for`` derives from it, fed the IMU's true displacements with 1 cm
noise: the oracle ladder's rung a), and prints its ATE next to the time: the synthetic walk
does not exercise the simulator's IMU error model (turn-on biases, scale factors, clipping).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_filter.py [--hours 1.0] [--repeat 1] [--numpy]
        [--generated go2 [--generated-seconds 120]]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import time

import numpy as np

from xionet_sim.filter import synthetic
from xionet_sim.filter.ekf import CloningEkf, EkfConfig
from xionet_sim.filter.runner import GroundTruthSource, InitialState, dead_reckoning, run_filter

TARGET_REALTIME = 1000.0
"""Issue 6's throughput target, seconds of IMU per compute second."""


class WindowedTruth(GroundTruthSource):
    """Noisy ground truth that asks for the network window, as a learned model does (and
    ignores it)."""

    uses_window = True


REPEAT = 1
"""Runs per stage; the fastest (wall and CPU separately) is reported."""


def _timed(fn):
    best_w = best_c = float("inf")
    for _ in range(REPEAT):
        w0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        best_w, best_c = min(best_w, time.perf_counter() - w0), min(best_c, time.process_time() - c0)
    return out, best_w, best_c


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hours", type=float, default=1.0, help="length of the synthetic sequence (default 1)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=1, help="runs per stage, best reported (default 1)")
    ap.add_argument("--numpy", action="store_true", help="force the numpy path even if numba is installed")
    ap.add_argument("--generated", choices=("go2", "anymal", "pedestrian"),
                    help="also time a simulated sequence of this platform (its default IMU preset)")
    ap.add_argument("--generated-seconds", type=float, default=120.0)
    args = ap.parse_args(argv)
    global REPEAT
    REPEAT = max(1, args.repeat)
    if args.numpy:
        CloningEkf.use_kernels = False
    path = "compiled kernels (numba)" if CloningEkf.use_kernels else "numpy"

    duration = args.hours * 3600.0
    tr = synthetic.random_walk(duration, seed=args.seed)
    gyro, accel, sg, sa = synthetic.add_imu_errors(tr, seed=args.seed + 1)
    init = InitialState.from_ground_truth(tr.t, tr.p, tr.q, tr.v)
    n = len(tr.t)
    print(f"sequence: {duration:.0f} s, {n} samples at 200 Hz, one thread; filter path: {path}")
    warm = 2001
    w0 = time.perf_counter()
    run_filter(tr.t[:warm], gyro[:warm], accel[:warm], GroundTruthSource(tr.p, 0.02, q=tr.q),
               EkfConfig(meas_cov_scale=1.0), init)
    print(f"warm-up (10 s of data; kernel compile or cache load): {time.perf_counter() - w0:.2f} s, not counted")
    rows = []

    _, w, c = _timed(lambda: dead_reckoning(tr.t, gyro, accel, init))
    rows.append(("dead reckoning (strapdown only)", w, c, 0))

    cfg20 = EkfConfig(gyro_noise_var=sg**2, accel_noise_var=sa**2, meas_cov_scale=1.0)
    _, w_prop, c_prop = _timed(lambda: run_filter(tr.t, gyro, accel, None, cfg20, init))
    rows.append(("propagation only (clone every 10)", w_prop, c_prop, 0))

    # a fresh source per run: the same noise in every repeat
    res, w_full, c_full = _timed(lambda: run_filter(tr.t, gyro, accel, GroundTruthSource(tr.p, 0.02, seed=2, q=tr.q),
                                                    cfg20, init))
    n_upd = len(res.updates.i)
    rows.append(("full filter, 20 Hz updates", w_full, c_full, n_upd))
    res_w, w_win, c_win = _timed(lambda: run_filter(tr.t, gyro, accel, WindowedTruth(tr.p, 0.02, seed=2, q=tr.q),
                                                    cfg20, init))
    assert np.array_equal(res_w.p, res.p)  # the window changes the cost, not the result
    rows.append(("  + network windows built", w_win, c_win, n_upd))

    cfg1 = EkfConfig(gyro_noise_var=sg**2, accel_noise_var=sa**2, meas_cov_scale=1.0, clone_every=200,
                     update_every=200)
    res1, w1, c1 = _timed(lambda: run_filter(tr.t, gyro, accel, GroundTruthSource(tr.p, 0.02, seed=2, q=tr.q), cfg1,
                                             init))
    rows.append(("full filter, 1 Hz updates", w1, c1, len(res1.updates.i)))

    print(f"{'stage':36s} {'wall s':>8s} {'cpu s':>8s} {'x real time (wall)':>19s} {'x real time (cpu)':>18s} {'updates':>8s}")
    for name, w, c, k in rows:
        print(f"{name:36s} {w:8.2f} {c:8.2f} {duration / w:19.0f} {duration / c:18.0f} {k:8d}")
    per_update = (c_full - c_prop) / max(n_upd, 1)
    per_block = c_prop / max((n - 1) // cfg20.clone_every, 1)
    print(f"propagation cost per 10-sample block (cpu): {per_block * 1e6:.0f} us; "
          f"update cost (20 Hz run minus propagation-only, cpu): {per_update * 1e6:.0f} us per update; "
          f"window cost: {(c_win - c_full) / max(n_upd, 1) * 1e6:.1f} us per update")
    ate20 = float(np.sqrt(np.mean(np.sum((res.p - tr.p) ** 2, axis=1))))
    print(f"sanity: 20 Hz ATE {ate20:.2f} m, accepted {res.stats.accepted}/{n_upd}")
    if args.generated:
        _time_generated(args.generated, args.generated_seconds, args.seed)
    for name, rate in (("propagation only", duration / c_prop), ("full filter, 20 Hz updates", duration / c_full),
                       ("full filter, 20 Hz updates + windows", duration / c_win),
                       ("full filter, 1 Hz updates", duration / c1)):
        print(f"target {TARGET_REALTIME:.0f}x real time (cpu): {name} {rate:.0f}x -> "
              f"{'met' if rate >= TARGET_REALTIME else 'NOT met'}")
    return 0


def _time_generated(platform: str, seconds: float, seed: int) -> None:
    """Rung (a) on one simulated sequence: filter time and ATE (what the synthetic walk misses)."""
    from xionet_sim.eval.pipeline import run_oracle
    from xionet_sim.sim.generate import DEFAULT_IMU, SIMULATORS, load_simulator

    w0 = time.perf_counter()
    seq = load_simulator(SIMULATORS[platform])(platform, seconds, seed, DEFAULT_IMU[platform])
    sim_s = time.perf_counter() - w0
    (traj, res), w, c = _timed(lambda: run_oracle(seq, seed=2))
    ate = float(np.sqrt(np.nanmean(np.sum((traj.p_est - traj.p_gt) ** 2, axis=1))))
    print(f"generated {platform} sequence (seed {seed}, {DEFAULT_IMU[platform]} IMU, {seconds:.0f} s; simulated in "
          f"{sim_s:.1f} s): filter {w:.2f} s wall, {c:.2f} s cpu = {seconds / c:.0f}x real time (cpu); "
          f"rung (a) ATE {ate:.2f} m, accepted {res.stats.accepted}, gated {res.stats.rejected_gating}, "
          f"diverged {res.stats.diverged or 'no'}")


if __name__ == "__main__":
    raise SystemExit(main())
