"""Residual gyro bias of real recordings against their motion capture: what the simulated
phone's turn-on bias should be, measured rather than guessed.

For every recording with a ground-truth attitude, fits ``gyro = M w_gt + b`` by least squares
over the whole recording, where ``w_gt`` is the body rate of the ground truth over 50 ms (the
gyro averaged over the same span) and ``M`` (3 x 3) absorbs the capture body's misalignment to
the sensor and scale errors. ``b`` is the bias left in the stream the reader delivers (Android:
the OS-calibrated gyro; iOS: the raw gyro minus the bias implied by the phone's attitude).
Prints ``b`` per axis, its norm, the mean of its world-vertical component (the part a
heading-invariant odometry measurement cannot observe), the fit's residual std and ``M``'s
largest departure from identity. Trust the rows with a small residual: a phone loose in a
pocket or swung in a hand moves against its capture body, and those fits are poor.

    .venv/bin/python benchmarks/bench_real_gyro_bias.py [--format tyrex] [--path ../shared/realdata/tyrex]

Reference: the ``phone`` preset's turn-on bias is 0.5 deg/s = 8.7e-3 rad/s (1 sigma per axis).
"""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path

import numpy as np

from xionet_sim import frames
from xionet_sim.data.formats.reading import read_dataset

SPAN_S = 0.05
"""Span of each rate comparison: long enough to average the capture's position noise, short
enough that the rate is nearly constant over it."""


def residual_bias(seq) -> dict | None:
    """The least-squares bias fit of one sequence, or None without a ground-truth attitude."""
    if seq.gt_q is None:
        return None
    q = seq.gt_q
    ok = np.isfinite(q).all(axis=1) & (seq.gt_valid if seq.gt_valid is not None else True)
    q = np.where(ok[:, None], q, [1.0, 0.0, 0.0, 0.0])
    h = max(1, round(0.5 * SPAN_S * seq.rate_hz))
    i = np.arange(h, len(q) - h)
    i = i[ok[i - h] & ok[i + h]]
    if len(i) < 100:
        return None
    w_gt = frames.body_rates(q, seq.t, 2 * h)[i - h]  # centred on sample i
    c = np.cumsum(np.vstack([np.zeros(3), seq.gyro]), axis=0)
    w_imu = (c[i + h] - c[i - h]) / (2 * h)
    A = np.hstack([w_gt, np.ones((len(i), 1))])
    X, *_ = np.linalg.lstsq(A, w_imu, rcond=None)
    b, M = X[3], X[:3].T
    vertical = frames.to_scipy(q[i]).apply(b)[:, 2]
    return {"bias": b, "vertical": float(vertical.mean()), "resid": float((w_imu - A @ X).std(axis=0).max()),
            "misfit": float(np.abs(M - np.eye(3)).max()), "samples": len(i)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--format", default="tyrex", help="a reader in xionet_sim.data.formats")
    ap.add_argument("--path", default=str(Path(__file__).resolve().parents[2] / "shared" / "realdata" / "tyrex"))
    args = ap.parse_args()
    fmt = importlib.import_module(f"xionet_sim.data.formats.{args.format}")
    found = read_dataset(fmt, args.path)
    print(f"{'sequence':<38s} {'b_x':>7s} {'b_y':>7s} {'b_z':>7s} {'|b|':>7s} {'vert':>7s}  (mrad/s)  resid rad/s  |M-I|")
    for seq in found.sequences:
        fit = residual_bias(seq)
        if fit is None:
            print(f"{seq.name:<38s} no ground-truth attitude")
            continue
        b = 1e3 * fit["bias"]
        print(f"{seq.name:<38s} {b[0]:7.1f} {b[1]:7.1f} {b[2]:7.1f} {np.linalg.norm(b):7.1f} {1e3 * fit['vertical']:7.1f}"
              f"  {fit['resid']:19.3f}  {fit['misfit']:.3f}")
    for s in found.skipped:
        print(f"skipped: {s.path}: {s.reason}")


if __name__ == "__main__":
    main()
