"""Online odometer speed: per-update latency and real-time factor on ONE core, torch vs onnxruntime.

For each preset (``cpu``, ``paper``) of the classifier and the X-IONet expert, two platforms
(untrained weights, seeded: the cost does not depend on the weights), a synthetic walk of
``--seconds`` (analytic IMU plus consumer MEMS noise, 200 Hz, 20 Hz updates) runs through:

* ``offline``: ``run_filter`` with ``eval.pipeline.RoutedSource`` (the benchmark's source:
  the ``Router`` module on a batch of one, per update);
* ``torch``: the :class:`~xionet_sim.Odometer`, sample by sample, torch backend (inference
  mode, one preallocated input tensor), checked equal to ``offline`` to the bit;
* ``onnx``: the same with onnxruntime (``intra_op_num_threads = 1``, IOBinding), checked
  within 1e-3 m of ``offline``.

Per update: median and p95 of the wall time of the ``push`` that completes an update block
(propagation + window + classifier + expert + fuse); the network's share (classifier and
expert timed alone on one window, CPU time per call over 200 calls). Real-time factor: seconds of IMU per
second of wall (and of process CPU) time for the whole stream. ``filter only`` is the same
stream with a constant measurement that still asks for the window: what the EKF costs.
On a shared machine the CPU-time factor is the better estimate of one free core.

``lockstep``: ``--streams`` walks (other seeds) scored at once, as the suites score their test
sequences (``filter.runner.run_filters`` through ``eval.pipeline.run_ekf_many``: each round of
updates runs the networks on one batch of windows), against the same walks one after the other
with one window per call, in the same run, at the EKF's default 20 Hz updates, at the
suites' 10 Hz and at 5 Hz (``run --update-hz 5``); checked within 1e-3 m of the one-at-a-time
trajectories.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_odometer.py [--seconds 20] [--presets cpu paper] [--streams 8]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from xionet_sim.eval import online
from xionet_sim.eval.pipeline import RoutedSource
from xionet_sim.filter import synthetic
from xionet_sim.filter.ekf import EkfConfig
from xionet_sim.filter.runner import FilterJob, InitialState, OnlineFilter, run_filter, run_filters
from xionet_sim.models import registry
from xionet_sim.train.checkpoint import save_checkpoint

TARGET_REALTIME = 50.0
"""Issue 17's target for the routed pipeline with cpu presets on one core."""
PLATFORMS = ["pedestrian", "quadruped"]


class ConstantWindowed:
    """A measurement that asks for the window (as a network does) and costs nothing."""

    def measure(self, x, i, j):
        return np.zeros(3), np.eye(3) * 0.01


def make_run(root: Path, preset: str) -> Path:
    """A benchmark-run layout with a classifier and two experts of ``preset``."""
    models = {}
    for seed, (label, name) in enumerate([("classifier", "classifier")] + [(f"expert/{p}", "xionet") for p in PLATFORMS]):
        torch.manual_seed(seed)
        kind = "classifier" if name == "classifier" else "regressor"
        d = root / preset / "cache" / "train" / f"k{seed}"
        d.mkdir(parents=True, exist_ok=True)
        save_checkpoint(d / "best.pt", registry.build(name, preset), name=name, preset=preset, overrides={},
                        kind=kind, platforms=PLATFORMS)
        (d / "done.json").write_text(json.dumps({"checkpoint": "best.pt", "fixed_cov": None}))
        models[label] = {"checkpoint": str((d / "best.pt").relative_to(root / preset))}
    (root / preset / "results.json").write_text(json.dumps({"platforms": PLATFORMS, "models": models}))
    return root / preset


def stream(make_odometer, t, gyro, accel):
    """Push every sample; per-update push latencies, wall and CPU seconds, the result."""
    odo = make_odometer()
    lat = []
    w0, c0 = time.perf_counter(), time.process_time()
    for k in range(len(t)):
        s = time.perf_counter()
        est = odo.push(t[k], gyro[k], accel[k])
        if est and est[-1].update:
            lat.append(time.perf_counter() - s)
    result = odo.finish()
    return np.array(lat), time.perf_counter() - w0, time.process_time() - c0, result, odo


def network_alone(models, n: int = 200) -> tuple[float, float]:
    """CPU seconds per call of the classifier and of one expert on one loaded window (the mean
    over ``n`` calls, process time: one thread, so what one free core spends)."""
    models.load(np.random.default_rng(0).standard_normal((6, 200)).astype(np.float32))
    out = []
    for fn in (models.route, lambda: models.expert(0)):
        for _ in range(10):
            fn()
        c0 = time.process_time()
        for _ in range(n):
            fn()
        out.append((time.process_time() - c0) / n)
    return out[0], out[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="length of the synthetic walk (default 20 s)")
    ap.add_argument("--presets", nargs="+", default=["cpu", "paper"])
    ap.add_argument("--backends", nargs="+", default=["offline", "torch", "onnx"])
    ap.add_argument("--streams", type=int, default=8, help="walks scored together in the lockstep rows (0: none)")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    tr = synthetic.random_walk(args.seconds, seed=0)
    gyro, accel, sg, sa = synthetic.add_imu_errors(tr, seed=1)
    init = InitialState.from_ground_truth(tr.t, tr.p, tr.q, tr.v)
    config = EkfConfig(gyro_noise_var=sg**2, accel_noise_var=sa**2)
    duration = float(tr.t[-1] - tr.t[0])
    print(f"stream: {duration:.0f} s of 200 Hz IMU ({len(tr.t)} samples), updates at 20 Hz; one thread "
          f"(torch {torch.get_num_threads()}, onnxruntime intra_op 1); load average {os.getloadavg()[0]:.1f} "
          f"on {os.cpu_count()} cores")
    w0 = time.perf_counter()
    run_filter(tr.t[:2001], gyro[:2001], accel[:2001], ConstantWindowed(), config, init)  # kernel cache load
    _, w_f, c_f, _, _ = stream(lambda: _Plain(OnlineFilter(ConstantWindowed(), config, init)), tr.t, gyro, accel)
    print(f"warm-up {time.perf_counter() - w0 - w_f:.1f} s; filter only (window built, no network): "
          f"{duration / w_f:.0f}x real time wall, {duration / c_f:.0f}x cpu")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for preset in args.presets:
            path = make_run(Path(tmp), preset)
            run = online.load_run(path)
            offline = None
            for backend in args.backends:
                if backend == "offline":
                    src = RoutedSource(run.classifier, run.experts, run.platforms)
                    src.measure(np.zeros((6, 200), np.float32), 0, 200)  # warm
                    src.decisions.clear()
                    c0, s0 = time.process_time(), time.perf_counter()
                    offline = run_filter(tr.t, gyro, accel, src, config, init)
                    w, c = time.perf_counter() - s0, time.process_time() - c0
                    n = len(offline.updates.i)
                    rows.append((preset, backend, w / n, float("nan"), duration / w, duration / c, float("nan"),
                                 float("nan"), "reference"))
                    continue
                if backend == "onnx" and not online.onnxruntime_available():
                    print("onnx: onnxruntime not installed, skipped")
                    continue
                source = online.load_models(path, backend, threads=1)
                clf_s, exp_s = network_alone(source.models)
                source.decisions.clear()
                lat, w, c, res, _ = stream(lambda s=source: online.Odometer(s, config, init), tr.t, gyro, accel)
                check = ""
                if offline is not None:
                    err = float(np.nanmax(np.abs(res.p - offline.p)))
                    check = "bitwise" if np.array_equal(res.p, offline.p) else f"max |dp| {err:.1e} m"
                rows.append((preset, backend, float(np.median(lat)), float(np.percentile(lat, 95)), duration / w,
                             duration / c, clf_s, exp_s, check))
    print(f"\n{'preset':7s} {'backend':8s} {'median ms':>9s} {'p95 ms':>7s} {'RT wall':>8s} {'RT cpu':>7s} "
          f"{'clf cpu ms':>10s} {'expert cpu ms':>13s} {'vs offline':>10s}  check")
    base = {r[0]: r for r in rows if r[1] == "offline"}
    for r in rows:
        ratio = r[4] / base[r[0]][4] if r[0] in base else float("nan")
        print(f"{r[0]:7s} {r[1]:8s} {1e3 * r[2]:9.2f} {1e3 * r[3]:7.2f} {r[4]:7.1f}x {r[5]:6.1f}x {1e3 * r[6]:10.2f} "
              f"{1e3 * r[7]:13.2f} {ratio:9.2f}x  {r[8]}")
    for preset in args.presets:
        by = {r[1]: r for r in rows if r[0] == preset}
        if "torch" in by and "onnx" in by:
            print(f"{preset}: onnx / torch real-time factor (wall) {by['onnx'][4] / by['torch'][4]:.2f}x, "
                  f"median update latency ratio torch / onnx {by['torch'][2] / by['onnx'][2]:.2f}")
    print("offline median = mean seconds per update over the whole run (run_filter gives no per-update times). "
          f"Target: cpu presets, routed, >= {TARGET_REALTIME:.0f}x real time on one core.")
    if args.streams > 1:
        lockstep(args, config)
    return 0


def lockstep(args, config: EkfConfig) -> None:
    """``--streams`` walks one at a time (one window per network call) and in lockstep (one
    batch per round of updates), per preset, backend and update rate: real-time factors (IMU
    seconds of all walks per second of CPU time) and their ratio."""
    import dataclasses

    walks = []
    for k in range(args.streams):
        tr = synthetic.random_walk(args.seconds, seed=10 + k)
        gyro, accel, _, _ = synthetic.add_imu_errors(tr, seed=20 + k)
        walks.append((tr, gyro, accel, InitialState.from_ground_truth(tr.t, tr.p, tr.q, tr.v)))
    total = sum(float(tr.t[-1] - tr.t[0]) for tr, *_ in walks)
    print(f"\nlockstep: {args.streams} walks of {args.seconds:.0f} s ({total:.0f} s of IMU), one thread; "
          "RT = IMU seconds / CPU seconds")
    print(f"{'preset':7s} {'backend':8s} {'updates':>7s} {'one by one':>10s} {'lockstep':>9s} {'ratio':>6s}  check")
    with tempfile.TemporaryDirectory() as tmp:
        for preset in args.presets:
            path = make_run(Path(tmp), preset)
            for backend in [b for b in args.backends if b in ("torch", "onnx")]:
                if backend == "onnx" and not online.onnxruntime_available():
                    continue
                models = online.load_models(path, backend, threads=1).models
                for every in (10, 20, 40):
                    cfg = dataclasses.replace(config, update_every=every)
                    c0 = time.process_time()
                    alone = [run_filter(tr.t, g, a, online.RoutedModels(models, PLATFORMS), cfg, init)
                             for tr, g, a, init in walks]
                    c_alone = time.process_time() - c0
                    sources = [online.RoutedModels(models, PLATFORMS) for _ in walks]
                    sources[0].measure_many([(sources[0], np.zeros((6, 200), np.float32), 0)] * 2)  # warm
                    sources[0].decisions.clear()
                    jobs = [FilterJob(tr.t, g, a, src, cfg, init) for (tr, g, a, init), src in zip(walks, sources)]
                    c0 = time.process_time()
                    together = run_filters(jobs, online.RoutedModels.together(sources))
                    c_lock = time.process_time() - c0
                    err = max(float(np.nanmax(np.abs(x.p - y.p))) for x, y in zip(alone, together))
                    print(f"{preset:7s} {backend:8s} {200 / every:5.0f}Hz {total / c_alone:9.1f}x {total / c_lock:8.1f}x "
                          f"{c_alone / c_lock:5.2f}x  max |dp| {err:.1e} m{'' if err < 1e-3 else ' MISMATCH'}")


class _Plain:
    """An OnlineFilter behind the Odometer's push/finish, for the filter-only row."""

    def __init__(self, f):
        self.f = f

    def push(self, t, g, a):
        return self.f.push(t, g, a)

    def finish(self):
        return self.f.finish()


if __name__ == "__main__":
    raise SystemExit(main())
