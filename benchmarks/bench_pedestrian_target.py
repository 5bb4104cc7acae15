"""Which displacement a pedestrian filter should be fed: the phone's or the body's (issue 12 item 5).

The network predicts the BODY's displacement (RoNIN's convention, and what ATE is scored on)
while the EKF's state is the PHONE's. For each placement and seed this simulates a 120 s walk
(one placement throughout) with an error-free IMU and with the phone preset, and runs the
filter on true displacements (1 cm noise):

* ``a``: of the phone, scored on the phone (oracle rung a);
* ``a_vs_body``: the same estimate scored on the body: what a phone-displacement target costs
  once the result is compared with the body (the lever offset, bounded);
* ``b``: of the body, scored on the body (rung b, with ``pipeline.LEVER_VAR_M2`` added to
  every measurement): what the inconsistent measurement model costs;
* ``lever``: RMS distance between phone and body.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_pedestrian_target.py [--seeds 1000,1001]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse

import numpy as np

from xionet_sim.eval.metrics import ate
from xionet_sim.eval.pipeline import ekf_config_for, run_oracle
from xionet_sim.sim.pedestrian import simulate_sequence

PLACEMENTS = "texting,swinging,front_pocket,back_pocket,running_hand"


def rungs(seq) -> dict:
    cfg = ekf_config_for(seq)
    on_phone, _ = run_oracle(seq, cfg, target="imu")
    k = np.searchsorted(seq.t, on_phone.t)
    on_body, _ = run_oracle(seq, cfg, target="body")
    return {"a": ate(on_phone.p_est, on_phone.p_gt), "a_vs_body": ate(on_phone.p_est, seq.target_p[k]),
            "b": ate(on_body.p_est, on_body.p_gt), "lever": ate(seq.gt_p[k], seq.target_p[k])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--placements", default=PLACEMENTS)
    ap.add_argument("--seeds", default="1000,1001")
    ap.add_argument("--duration", type=float, default=120.0)
    args = ap.parse_args()
    keys = ("a", "a_vs_body", "b", "lever")
    print(f"{'placement':<14} {'seed':>5}  " + "  ".join(f"{imu + ':' + k:>16}" for imu in ("ideal", "phone") for k in keys))
    rows = {"ideal": [], "phone": []}
    for placement in args.placements.split(","):
        for seed in (int(s) for s in args.seeds.split(",")):
            options = {"placement": placement, "placement_changes": 0}
            cells = []
            for label, imu in (("ideal", "error_free:phone"), ("phone", "phone")):
                r = rungs(simulate_sequence("pedestrian", args.duration, seed, imu, options))
                rows[label].append(r)
                cells += [f"{r[k]:16.2f}" for k in keys]
            print(f"{placement:<14} {seed:>5}  " + "  ".join(cells), flush=True)
    for label, rs in rows.items():
        print(f"{label}: median " + ", ".join(f"{k} {np.median([r[k] for r in rs]):.2f} m" for k in keys)
              + f"; b < a_vs_body in {sum(r['b'] < r['a_vs_body'] for r in rs)}/{len(rs)}")


if __name__ == "__main__":
    main()
