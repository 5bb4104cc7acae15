"""Where a network's 1 s window error comes from: speed, heading or height, per mode and person.

A mean window error (``results.md``'s "Displacement error per 1 s test window") says how far off a
network is, not why. This splits each window's error along the true horizontal motion (too short
or too long: the speed), across it (the heading) and vertically
(``eval.metrics.window_error_parts``), per simulated carrying mode, and per sequence as the ratio
of predicted to true horizontal distance. Where the store holds simulated people it correlates
that ratio with each person's gait parameters: a strong correlation means the network reads the
distance from a parameter that does not set it (or misses one that does).

    # a suite run's pedestrian expert on its test set, and on its own training people
    python benchmarks/bench_window_errors.py --run runs/quick --model expert/pedestrian --data sim-pedestrian
    python benchmarks/bench_window_errors.py --run runs/quick --model expert/pedestrian \\
        --data sim-pedestrian-train --split train
    # or any checkpoint and store
    python benchmarks/bench_window_errors.py --checkpoint best.pt --store STORE --split test

What it showed (2026-12-24, the quick demo at c0d3b8c, ground-truth attitude): the pedestrian
expert's walking-mode error is mostly speed, not heading (along-track RMS 0.39-0.53 m, across
0.25-0.28 m, median direction error 9-12 degrees in the pockets), it predicts too little distance
on its own training people too (ratio 0.73-0.84 in the pockets and the bag), and its per-person
ratio spreads 0.71-1.13 there. See the 2026-12-24 closing note for the experiments that followed.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from xionet_sim.data.dataset import WindowDataset
from xionet_sim.data.store import DatasetStore
from xionet_sim.data.windows import WindowSpec
from xionet_sim.eval.benchmark import window_modes
from xionet_sim.eval.metrics import window_error_parts
from xionet_sim.train.checkpoint import load_checkpoint

WALKER_FIELDS = ("step_length_m", "cadence_hz", "height_m", "bob_m", "pocket_flex_share")


def _find(run: Path, kind: str, key: str, value: str) -> Path:
    """The cache entry of a suite run whose ``done.json`` names ``value`` (a model label or a
    dataset name)."""
    for done in sorted((run / "cache" / kind).glob("*/done.json")):
        info = json.loads(done.read_text())
        name = info.get(key) if kind == "train" else info.get("dataset", {}).get("name")
        if name == value:
            return done.parent
    raise SystemExit(f"{run}: no {kind} entry named {value!r} under cache/{kind}")


def predict(model, ds: WindowDataset, store: DatasetStore):
    mode_of = window_modes(store, ds)
    pred, true, seq, modes = [], [], [], []
    with torch.no_grad():
        for batch in torch.utils.data.DataLoader(ds, batch_size=256):
            pred.append(model(batch["x"])["disp"].double().numpy())
            true.append(batch["y"].double().numpy())
            seq.append(batch["seq"].numpy())
            modes += [mode_of(int(s), int(i)) or "-" for s, i in zip(batch["seq"], batch["start"])]
    return np.concatenate(pred), np.concatenate(true), np.concatenate(seq), np.array(modes)


def ratio(pred: np.ndarray, true: np.ndarray) -> float:
    return float(np.linalg.norm(pred[:, :2], axis=1).sum() / max(np.linalg.norm(true[:, :2], axis=1).sum(), 1e-9))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=Path, help="a suite run directory (runs/<suite>)")
    ap.add_argument("--model", default="expert/pedestrian", help="model label in the run (e.g. RoNIN-ResNet)")
    ap.add_argument("--data", default="sim-pedestrian", help="dataset name in the run")
    ap.add_argument("--checkpoint", type=Path, help="a checkpoint instead of --run/--model")
    ap.add_argument("--store", type=Path, help="a dataset store instead of --run/--data")
    ap.add_argument("--split", default="test")
    ap.add_argument("--stride", type=int, default=100, help="samples between windows")
    args = ap.parse_args()

    ckpt = args.checkpoint or _find(args.run, "train", "label", args.model) / "best.pt"
    store = DatasetStore(args.store or _find(args.run, "data", "name", args.data))
    model, _ = load_checkpoint(ckpt)
    model.eval()
    ds = WindowDataset(store, split=args.split, spec=WindowSpec(stride=args.stride))
    pred, true, seq, modes = predict(model, ds, store)
    parts = window_error_parts(pred, true)
    norm = np.linalg.norm(pred - true, axis=1)
    moving = parts["moving"]

    def rms(x):
        return float(np.sqrt(np.mean(x**2)))

    print(f"{ckpt} on {store.root} ({args.split}, {len(norm)} windows)\n")
    print("| mode | windows | mean error (m) | true (m) | along mean | along RMS | across RMS | vertical RMS "
          "| median abs direction error (deg) | predicted / true distance |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for m in [*sorted(set(modes)), "all"]:
        k = modes == m if m != "all" else np.ones(len(modes), bool)
        mk = k & moving
        angle = float(np.median(np.abs(parts["angle_deg"][mk]))) if mk.any() else float("nan")
        print(f"| {m} | {k.sum()} | {norm[k].mean():.3f} | {np.linalg.norm(true[k], axis=1).mean():.2f} "
              f"| {parts['along'][k].mean():+.3f} | {rms(parts['along'][k]):.3f} | {rms(parts['cross'][k]):.3f} "
              f"| {rms(parts['vertical'][k]):.3f} | {angle:.1f} | {ratio(pred[mk], true[mk]):.2f} |")

    rows = []
    print("\n| sequence | moving windows | predicted / true distance | modes |")
    print("|---|---:|---:|---|")
    for s in np.unique(seq):
        k = (seq == s) & moving
        if k.sum() < 5:
            continue
        name = ds.sequence_names[int(s)]
        r = ratio(pred[k], true[k])
        print(f"| {name} | {k.sum()} | {r:.2f} | {', '.join(sorted(set(modes[k])))} |")
        walker = store.load(name).meta.get("walker") or {}
        if all(f in walker for f in WALKER_FIELDS):
            rows.append([r] + [float(walker[f]) for f in WALKER_FIELDS])
    if len(rows) >= 4:
        table = np.array(rows)
        print(f"\nper-sequence ratio: mean {table[:, 0].mean():.3f}, sd {table[:, 0].std(ddof=1):.3f} "
              f"({len(rows)} sequences)")
        print("correlation of the ratio with the person's gait parameters:")
        for j, field in enumerate(WALKER_FIELDS, start=1):
            spread = table[:, j].std()
            c = float(np.corrcoef(table[:, 0], table[:, j])[0, 1]) if spread > 0 else float("nan")
            print(f"  {field:18s} {c:+.2f}")
        step_per_height = table[:, 1] / table[:, 3]
        print(f"  {'step / height':18s} {float(np.corrcoef(table[:, 0], step_per_height)[0, 1]):+.2f}")


if __name__ == "__main__":
    main()
