"""``xionet-sim realism``: simulated vs real pedestrian IMU, per carrying mode.

Reads the real recordings with the project's Tyrex reader, simulates the same carrying modes
(the Tyrex-like "room" scenario: loops with frequent turns in a small area) with the IMU preset
of the real phone (``nexus5`` -> ``phone_2g``, ``iphone5`` -> ``phone``; ``--imu`` overrides), and
prints the table of :mod:`xionet_sim.eval.realism`; writes ``realism.json``, ``realism.png``
and ``realism.txt`` into ``--out``. Exit status 0 whether or not the targets are met (the
table says which are); 2 on a user error.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from ..errors import ConfigError, DataFormatError
from ..eval import realism

MAX_DURATION_S = 120.0
DEFAULT_PEOPLE = 2


def register(subparsers) -> None:
    p = subparsers.add_parser("realism", help="compare simulated and real pedestrian IMU per carrying mode",
                              description="Step frequency, |accel| and |gyro| distributions and band powers of simulated "
                                          "vs real phone IMU, per carrying mode (real data via the Tyrex reader).")
    p.add_argument("--real", type=Path, required=True, help="root of a Tyrex-layout dataset (folder holding datasets/)")
    p.add_argument("--out", type=Path, default=Path("runs/realism"), help="output folder (default %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="base seed of the simulated people (default %(default)s)")
    p.add_argument("--duration", type=float, default=None,
                   help=f"seconds simulated per person (default: the real recordings' mean duration, at most {MAX_DURATION_S:.0f} s)")
    p.add_argument("--people", type=int, default=DEFAULT_PEOPLE, help="simulated people per mode (default %(default)s)")
    p.add_argument("--imu", default="auto", help="IMU preset for the simulation, or 'auto' to match the real phone")
    p.add_argument("--scenario", default="room", help="pedestrian scenario (default %(default)s)")
    p.set_defaults(func=handler)


def _preset_for(seq, override: str) -> str:
    from ..sim.imu import PRESETS

    if override != "auto":
        return override
    phone = str(seq.meta.get("phone") or "").lower()
    return phone if phone in PRESETS else "phone"


def run(real_root: Path, out: Path, seed: int = 0, duration: float | None = None, people: int = DEFAULT_PEOPLE,
        imu: str = "auto", scenario: str = "room", progress=print) -> dict:
    """Compare and write the outputs; returns the per-mode results."""
    from ..data import formats
    from ..data.formats import tyrex
    from ..data.store import atomic_path, write_json_atomic
    from ..sim import placements as plc
    from ..sim.pedestrian import simulate_sequence

    if duration is not None and duration < 20.0:
        raise ConfigError(f"--duration: at least 20 s are needed for {realism.WINDOW_S:.0f} s spectral windows, got {duration}")
    if people < 1:
        raise ConfigError(f"--people: at least 1, got {people}")
    if not Path(real_root).exists():
        raise DataFormatError(real_root, None, "no such folder (expected a Tyrex-layout dataset root)")
    read = formats.read_dataset(tyrex, real_root)
    for item in read.skipped:
        progress(f"realism: skipped ({item.kind}) {item.path}: {item.reason}")
    real = read.sequences
    by_mode = defaultdict(list)
    for s in real:
        by_mode[s.meta.get("carrying_mode")].append(s)
    stats_by_mode, results, skipped = {}, {}, []
    for mode in sorted(m for m in by_mode if m):
        try:
            placement = plc.get(mode).name
        except ConfigError:
            skipped.append(mode)
            continue
        preset = _preset_for(by_mode[mode][0], imu)
        # follow the real protocol: its length, its lead-in and lead-out without walking
        bounds = np.array([realism.gait_bounds(realism.norms(s)[0]) for s in by_mode[mode]])
        lead_in, lead_out = (float(v) for v in bounds.mean(axis=0))
        dur = duration or min(MAX_DURATION_S, float(np.mean([s.duration for s in by_mode[mode]])))
        lead_in, lead_out = min(lead_in, 0.25 * dur), min(lead_out, 0.25 * dur)
        sims = []
        for i in range(people):
            sim_seed = seed * 1000 + 17 * i + plc.PLACEMENT_CODES[placement]
            progress(f"realism: simulating {mode} ({preset}), person {i + 1}/{people}, seed {sim_seed}")
            sims.append(simulate_sequence("pedestrian", dur, sim_seed, preset,
                                          {"scenario": scenario, "placement": placement, "placement_changes": 0,
                                           "lead_in_s": lead_in, "lead_out_s": lead_out}))
        r_stats, s_stats = realism.imu_stats(by_mode[mode]), realism.imu_stats(sims)
        res = realism.compare_mode(r_stats, s_stats)
        res["real_sequences"] = [s.name for s in by_mode[mode]]
        res["sim_imu"] = preset
        res["protocol"] = {"duration_s": dur, "lead_in_s": lead_in, "lead_out_s": lead_out}
        res["sim_people"] = [{k: s.meta[k] for k in ("cadence_hz", "step_length_m", "speed_mps", "height_m", "person_seed")} for s in sims]
        results[mode] = res
        stats_by_mode[mode] = (r_stats, s_stats)
    if not results:
        raise DataFormatError(real_root, "carrying_mode", f"no carrying mode the simulator knows (found {sorted(by_mode)})")
    table = realism.format_table(results)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    report = {"config": {"real": str(real_root), "seed": seed, "duration_s": duration, "people": people, "imu": imu,
                         "scenario": scenario, "analysis_rate_hz": realism.ANALYSIS_RATE_HZ,
                         "step_band_hz": realism.STEP_BAND_HZ, "bands_hz": realism.BANDS_HZ,
                         "tolerance": realism.PERCENTILE_TOLERANCE},
              "modes": results, "skipped_modes": skipped,
              "all_passed": all(r["passed"] for r in results.values())}
    write_json_atomic(out / "realism.json", report)
    with atomic_path(out / "realism.png", suffix=".png") as tmp:
        realism.plot(results, stats_by_mode, tmp)
    with atomic_path(out / "realism.txt") as tmp:
        tmp.write_text(table + "\n")
    print(table)
    return report


def handler(args) -> int:
    run(args.real, args.out, args.seed, args.duration, args.people, args.imu, args.scenario)
    return 0
