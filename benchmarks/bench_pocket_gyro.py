"""Gyro power per axis and band, real against simulated, for the modes where the phone rides in a
pocket: what ``realism``'s |gyro| percentiles cannot tell apart (a phone rocking in its pocket at
each foot strike, the share of the hip's swing it turns through).

Both sides go through the networks' own frame (``data.windows.network_frame``: gravity-aligned,
the phone's heading at the window's first sample, the attitude the pipeline really has), in
non-overlapping 1 s windows; the simulated people follow ``realism``'s protocol (the "room"
scenario, the real phone's IMU preset, lead-in and lead-out standing). Prints, per mode, the
mean power of each gyro axis (x, y: horizontal, z: vertical) in the bands below, in (rad/s)^2,
for the real recordings and the simulated people, and their ratio.

    .venv/bin/python benchmarks/bench_pocket_gyro.py [--path ../shared/realdata/tyrex] [--people 3]

Reference (the shared recordings, 3 people x 60 s): before the walker's pocket jolts the
simulated pocket phones had 0.1-0.6x the real power at 3.5-20 Hz walking (front and back
pocket) and 0.03-0.9x running (0.03-0.1x on the vertical axis); the running pocket's flexion
axis had 3x the real power at the stride and step frequencies.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from xionet_sim.commands.realism import _preset_for
from xionet_sim.data.formats import tyrex
from xionet_sim.data.formats.reading import read_dataset
from xionet_sim.data.sequence import CANONICAL_RATE_HZ, resample
from xionet_sim.eval.pipeline import network_only_windows
from xionet_sim.sim import placements as plc
from xionet_sim.sim.pedestrian import simulate_sequence

BANDS_HZ = ((0.5, 2.2), (2.2, 3.5), (3.5, 6.5), (6.5, 10.0), (10.0, 20.0))
"""Stride and step frequencies, the step's harmonics, the jolts, the ringing."""
POCKET_MODES = ("front_pocket", "back_pocket", "running_pocket")


def gyro_band_power(X: np.ndarray) -> np.ndarray:
    """(3 axes, len(BANDS_HZ)) mean power of the gyro channels of windows ``X`` [M, 6, W] (one-sided,
    each window's mean removed)."""
    g = X[:, :3, :].astype(np.float64)
    g = g - g.mean(axis=2, keepdims=True)
    f = np.fft.rfftfreq(g.shape[2], 1.0 / CANONICAL_RATE_HZ)
    p = (np.abs(np.fft.rfft(g, axis=2)) ** 2).mean(axis=0) * 2.0 / g.shape[2] ** 2
    return np.array([[p[a][(f >= lo) & (f < hi)].sum() for lo, hi in BANDS_HZ] for a in range(3)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--path", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "realdata" / "tyrex")
    ap.add_argument("--people", type=int, default=3, help="simulated people per mode (default %(default)s)")
    ap.add_argument("--duration", type=float, default=60.0, help="seconds per simulated person (default %(default)s)")
    args = ap.parse_args()
    read = read_dataset(tyrex, args.path)
    print(f"bands (Hz): {' '.join(f'{lo:g}-{hi:g}' for lo, hi in BANDS_HZ)}; power in (rad/s)^2, network frame")
    for mode in POCKET_MODES:
        real = [resample(s) for s in read.sequences if s.meta.get("carrying_mode") == mode]
        if not real:
            print(f"{mode}: no real recording in {args.path}")
            continue
        preset = _preset_for(real[0], "auto")
        # the standing lead-in and lead-out of the real protocol: 3 windows off each end
        p_real = gyro_band_power(np.concatenate([network_only_windows(s)[1][3:-3] for s in real]))
        sims = [simulate_sequence("pedestrian", args.duration, 17 * i + plc.PLACEMENT_CODES[mode], preset,
                                  {"scenario": "room", "placement": mode, "placement_changes": 0,
                                   "lead_in_s": 3.0, "lead_out_s": 3.0}) for i in range(args.people)]
        p_sim = gyro_band_power(np.concatenate([network_only_windows(s)[1][4:-4] for s in sims]))
        print(f"\n{mode} ({len(real)} real recording(s), {preset}; {args.people} simulated people x {args.duration:g} s)")
        for a, axis in enumerate("xyz"):
            cells = "  ".join(f"{r:6.3f} {s:6.3f} ({s / r if r > 0 else float('inf'):4.1f}x)"
                              for r, s in zip(p_real[a], p_sim[a]))
            print(f"  gyro {axis}  real sim (ratio): {cells}")


if __name__ == "__main__":
    main()
