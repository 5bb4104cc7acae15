"""Simulated trunk-IMU figures of a trotting quadruped against a real Go1 trot (issue 15 item 4).

Simulates ``--sequences`` trots per terrain and prints the figures of
:mod:`xionet_sim.eval.quadruped_realism` against ``GO1_TROT``, with the relative errors.
``--legacy`` repeats the run in the same process with the contact and landing of earlier
releases (MuJoCo's default 0.02 s contact time constant, swings that end at rest), so that the
effect of the two is measured in one run.

    python benchmarks/bench_quadruped_realism.py --sequences 3 --legacy

Where it stands (2026-12-22, ``--sequences 5``): 7 of 7 figures within 25 % on seeds 0-4 and
100-104, 6 of 7 on 200-204 (dominant frequency +27 %). Before the trot cycle went from 0.36 to
0.42 s (with attitude terms that hold it), the stance bob and the compliant IMU mount
(``sim/mount.py``) it was 4 of 7: |accel| p95 -29 %, |gyro| p50 -27 %, 5.8 against 4.0 Hz.
``tests/test_quadruped_realism.py`` checks the seeds 0-4 set.
"""

from __future__ import annotations

import argparse
import contextlib

from xionet_sim.eval import quadruped_realism as qr
from xionet_sim.sim import quadruped, robots


@contextlib.contextmanager
def legacy_contacts():
    saved = robots.CONTACT_TIMECONST_S, quadruped.TOUCHDOWN_SPEED_RANGE_MPS
    robots.CONTACT_TIMECONST_S, quadruped.TOUCHDOWN_SPEED_RANGE_MPS = 0.02, (0.0, 0.0)
    try:
        yield
    finally:
        robots.CONTACT_TIMECONST_S, quadruped.TOUCHDOWN_SPEED_RANGE_MPS = saved


def simulate(args, terrain: str) -> list:
    return [quadruped.simulate_sequence(args.robot, args.duration, args.seed + i, "mems",
                                        {"scenario": args.scenario, "gait": "trot", "terrain": terrain})
            for i in range(args.sequences)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="go2")
    ap.add_argument("--sequences", type=int, default=3, help="per terrain")
    ap.add_argument("--duration", type=float, default=25.0)
    ap.add_argument("--scenario", default="forward")
    ap.add_argument("--terrains", default="flat,rough")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--legacy", action="store_true", help="also run with the earlier contact and landing")
    args = ap.parse_args()
    variants = [("current", contextlib.nullcontext)] + ([("legacy", legacy_contacts)] if args.legacy else [])
    print(f"{args.robot} trot, {args.sequences} x {args.duration:.0f} s per terrain ({args.terrains}), "
          f"scenario {args.scenario}, against a real Go1 trot")
    print(f"{'figure':<16} {'Go1':>7} " + " ".join(f"{name:>16}" for name, _ in variants))
    rows = {}
    for name, ctx in variants:
        with ctx():
            seqs = [s for terrain in args.terrains.split(",") for s in simulate(args, terrain)]
        rows[name] = qr.compare(qr.GO1_TROT, qr.quadruped_stats(seqs))
    for k in qr.FIGURES:
        cells = " ".join(f"{rows[n]['sim'][k]:8.3f} ({100 * rows[n]['relative_error'][k]:+4.0f}%)" for n, _ in variants)
        print(f"{k:<16} {getattr(qr.GO1_TROT, k):7.3f} {cells}")
    for name, _ in variants:
        print(f"{name}: {sum(rows[name]['checks'].values())}/{len(qr.FIGURES)} figures within "
              f"{int(qr.TOLERANCE * 100)} %")


if __name__ == "__main__":
    main()
