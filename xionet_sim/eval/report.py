"""Benchmark reports: ``results.json``, ``results.md`` and PNG plots, re-renderable from the JSON.

The report is a pure function of ``results.json`` and the trajectory files the harness cached,
so ``xionet-sim report DIR`` rebuilds tables and plots without re-running anything.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from ..data.store import atomic_path, write_json_atomic
from ..errors import BenchmarkError
from ..models.classifier import HOLD_S
from . import sim_to_real, stats

RESULTS_JSON = "results.json"
RESULTS_MD = "results.md"
PAPER_TABLE = {  # the paper's Table I and ablations (ATE/RTE in metres) for orientation only
    "RoNIN seen": (3.10, 2.42), "RoNIN unseen": (4.79, 4.05), "GrandTour": (5.37, 4.18), "Go2": (1.03, 0.84),
}


RUNG_A0 = "(a0) EKF + true IMU displacement, error-free IMU"
RUNG_A1 = "(a1) EKF + true IMU displacement, true gyro bias removed"
RUNG_A = "(a) EKF + true IMU displacement"
RUNG_C = "(c) network, true attitude"
LADDER = (RUNG_A0, RUNG_A1, RUNG_A, "(b) EKF + true target displacement", RUNG_C, "w/o EKF",
          "X-IONet")
"""The oracle ladder, rung by rung; each adds one thing the real pipeline lacks: (a0) the filter
on the true displacements (1 cm noise) of an error-free copy of the sensor on the same motion,
(a1) on its own sensor's with the simulated gyro bias (``extras["gt_gyro_bias"]``) subtracted
(both simulated data only), (a) on its own sensor's, (b) on the odometry target's (for people
the body, so the phone-body lever enters), (c) the network with the true attitude, (d) the
network with the attitude the pipeline really has ("w/o EKF": the device's estimate), (e) the
full pipeline (network in the EKF, windows rotated by the filter's attitude)."""

LADDER_CAUSE = {
    RUNG_A0: "the filter itself",
    RUNG_A1: ("the IMU's errors other than the gyro bias: scale factors and misalignment, which the filter has no "
              "states for (on a phone mostly the accelerometer's, on a level robot the gyro's about the vertical; "
              "benchmarks/bench_oracle_budget.py), white noise, accelerometer bias"),
    RUNG_A: ("the gyro bias: its component about the vertical is unobservable from displacements (a displacement "
             "in the gravity-aligned frame is heading-invariant), so the heading drifts with it unless the "
             "device's tilting brings every sensor axis near the horizontal"),
    "(b) EKF + true target displacement": "the IMU-to-target lever (measurement model)",
    RUNG_C: "the network",
    "w/o EKF": "the attitude",
    "X-IONet": "the filter fusing the network",
}
"""What the step up to a rung adds, from the rung below it (the first is judged against zero)."""


REFERENCE_GROUP = "reference"
STANDING_STILL = "standing still"
"""The reference rows: ``eval.pipeline.standing_still`` on every test sequence, the floor a
method must beat (Tyrex's walks stay in a 4.5 m room, so not moving scores a small ATE)."""

NETWORK_ONLY_GROUP = "network_only"
"""Rows of the baselines' rung (d): each model's displacements integrated with the device
attitude, no EKF (X-IONet's are the ``"w/o EKF"`` rows)."""


def network_only_title(method: str) -> str:
    """The method name of ``method``'s network-only rows (rung d)."""
    return "w/o EKF" if method == "X-IONet" else f"{method} w/o EKF"


def ekf_against_network_only(rows: list[dict]) -> list[dict]:
    """Every main-table method's EKF run (rung e) against its own network-only run (rung d), per
    dataset: ATE of both, wins (the EKF lower) and the paired Wilcoxon p over shared sequences."""
    main = aggregate(rows, "main")
    bare = {**aggregate(rows, "ablation"), **aggregate(rows, NETWORK_ONLY_GROUP)}
    out = []
    for method, per in main.items():
        alone = bare.get(network_only_title(method), {})
        for ds, cell in per.items():
            if ds not in alone:
                continue
            cmp = stats.paired_comparison(cell["per_sequence"]["ate"], alone[ds]["per_sequence"]["ate"])
            out.append({"method": method, "dataset": ds, "ekf_ate": cell["ate"], "network_only_ate": alone[ds]["ate"],
                        **cmp})
    return out


def ekf_against_network_only_lines(records: list[dict]) -> list[str]:
    if not records:
        return []
    lines = ["## The EKF against the network alone, per model (rung e vs rung d; ATE, metres)", "",
             ("Network alone: the model's displacements integrated with the device's own attitude. Wins: "
              "sequences where the EKF is lower; p: paired two-sided Wilcoxon over shared sequences."), "",
             "| method | dataset | EKF | network alone | wins / losses | Wilcoxon p |", "|---|---|---:|---:|---:|---:|"]
    for r in records:
        p = "—" if r["p"] is None else f"{r['p']:.3g}"
        lines.append(f"| {r['method']} | {r['dataset']} | {_fmt(r['ekf_ate'])} | {_fmt(r['network_only_ate'])} | "
                     f"{r['wins']} / {r['losses']} | {p} |")
    worse = [r for r in records if math.isfinite(r["mean_diff"]) and r["mean_diff"] > 0]
    lines += ["", ("The EKF is better on average for every model on every dataset." if not worse else
                   "The EKF is worse on average than the network alone for: " + ", ".join(
                       f"{r['method']} on {r['dataset']} (+{r['mean_diff']:.2f} m"
                       + (", significant" if r["p"] is not None and r["p"] < stats.ALPHA else ", not significant")
                       + ")" for r in worse) + "."), ""]
    return lines


def step_cause(rung: dict, below: dict | None) -> str:
    """:data:`LADDER_CAUSE` of ``rung`` given the rung present below it: (a) straight above (a0)
    adds all of the IMU's errors, (a) with nothing below is the filter and its sensor together."""
    if rung["method"] == RUNG_A and below is None:
        return "the filter on its own IMU (filter and sensor errors together)"
    if rung["method"] == RUNG_A and below["method"] == RUNG_A0:
        return ("the IMU's errors (gyro bias first: its vertical component is unobservable from displacements, "
                "a displacement in the gravity-aligned frame being heading-invariant)")
    return LADDER_CAUSE[rung["method"]]


def ladder(rows: list[dict]) -> dict[str, list[dict]]:
    """dataset -> the rungs present, in order: {rung, ate, rte, n, failed, ate_lo, ate_hi}."""
    out: dict[str, list[dict]] = {}
    for ds in dict.fromkeys(r["dataset"] for r in rows):
        rungs = []
        for k, method in enumerate(LADDER, 1):
            rs = [r for r in rows if r["dataset"] == ds and r["method"] == method]
            if not rs:
                continue
            ates = [r["ate"] for r in rs if r["ate"] is not None and math.isfinite(r["ate"])]
            rungs.append({"rung": k, "method": method, "ate": _mean(ates), "rte": _mean(r["rte"] for r in rs),
                          "n": len({r["sequence"] for r in rs}), "failed": sum(bool(r.get("diverged")) for r in rs),
                          "ate_min": min(ates) if ates else float("nan"), "ate_max": max(ates) if ates else float("nan")})
        if rungs:
            out[ds] = rungs
    return out


def worst_step(rungs: list[dict]) -> tuple[dict, float, dict | None] | None:
    """The rung whose step up from the one below it (from 0 for the first) adds the most ATE,
    that step, and the rung below it (``None`` for the first)."""
    best, prev, below = None, 0.0, None
    for r in rungs:
        if not math.isfinite(r["ate"]):
            continue
        step = r["ate"] - prev
        if best is None or step > best[1]:
            best = (r, step, below)
        prev, below = r["ate"], r
    return best


def _mean(values) -> float:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(vals)) if vals else float("nan")


def _fmt(v: float, best: bool = False) -> str:
    if v is None or not math.isfinite(v):
        return "—"
    s = f"{v:.2f}"
    return f"**{s}**" if best else s


def aggregate(rows: list[dict], group: str | None = None) -> dict[str, dict[str, dict]]:
    """method -> dataset -> {ate, rte, drift_pct, n, diverged, ate_ci, rte_ci, per_sequence}.

    ``ate``/``rte`` are means over the finite test sequences, ``*_ci`` their 95 % percentile
    bootstrap interval over sequences (None with one sequence), ``per_sequence`` maps
    ``{"ate"|"rte": {sequence: value}}`` for the paired tests."""
    table: dict[str, dict[str, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        if group is None or r.get("group") == group:
            table[r["method"]][r["dataset"]].append(r)
    out: dict[str, dict[str, dict]] = {}
    for method, per_ds in table.items():
        out[method] = {}
        for ds, rs in per_ds.items():
            per_seq = {m: _per_sequence(rs, m) for m in METRICS}
            out[method][ds] = {
                "ate": _mean(per_seq["ate"].values()), "rte": _mean(per_seq["rte"].values()),
                "drift_pct": _mean(r.get("drift_pct") for r in rs), "n": len({r["sequence"] for r in rs}),
                "diverged": sum(bool(r.get("diverged")) for r in rs),
                **{f"{m}_ci": stats.bootstrap_ci(per_seq[m].values()) for m in METRICS},
                "per_sequence": per_seq,
            }
    return out


def _per_sequence(rows: list[dict], metric: str) -> dict[str, float]:
    """sequence -> its finite value of ``metric``; with several training seeds, the mean over them."""
    vals: dict[str, list[float]] = defaultdict(list)
    for r in rows:
        if _finite(r.get(metric)):
            vals[r["sequence"]].append(float(r[metric]))
    return {k: float(np.mean(v)) for k, v in vals.items()}


def seed_spread(rows: list[dict], group: str = "main") -> dict[str, dict[str, dict]]:
    """method -> dataset -> {seeds, ate_mean, ate_std, rte_mean, rte_std} across training seeds:
    each seed's mean over sequences, then their mean and sample standard deviation (ddof 1).
    Empty unless the rows carry more than one ``train_seed``."""
    if len({r.get("train_seed") for r in rows}) < 2:
        return {}
    per: dict = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    for r in rows:
        if r.get("group") == group:
            per[r["method"]][r["dataset"]][r.get("train_seed")].append(r)
    out: dict = {}
    for method, per_ds in per.items():
        out[method] = {}
        for ds, by_seed in per_ds.items():
            cell = {"seeds": sorted(by_seed, key=str)}
            for m in METRICS:
                means = finite_list(_mean(r[m] for r in rs) for rs in by_seed.values())
                cell[f"{m}_mean"] = float(np.mean(means)) if means else float("nan")
                cell[f"{m}_std"] = float(np.std(means, ddof=1)) if len(means) > 1 else float("nan")
            out[method][ds] = cell
    return out


def finite_list(values) -> list[float]:
    return [float(v) for v in values if _finite(v)]


def first_seed_rows(results: dict) -> list[dict]:
    """The rows of the first training seed (all rows when the run had one seed)."""
    seeds = results.get("train_seeds")
    if not seeds:
        return results["rows"]
    return [r for r in results["rows"] if r.get("train_seed", seeds[0]) == seeds[0]]


METRICS = ("ate", "rte")
"""The metrics of the result tables (lower is better)."""


def _finite(v) -> bool:
    return v is not None and isinstance(v, (int, float)) and math.isfinite(v)


def best_test(agg: dict, methods: list[str], dataset: str, metric: str) -> dict | None:
    """The lowest-mean method of a column against the runner-up: a paired Wilcoxon signed-rank
    test on the sequences both scored; ``significant`` when p < :data:`stats.ALPHA`."""
    ranked = sorted((agg[x][dataset][metric], x) for x in methods
                    if dataset in agg.get(x, {}) and math.isfinite(agg[x][dataset][metric]))
    if len(ranked) < 2:
        return None
    (_, best), (_, second) = ranked[0], ranked[1]
    cmp = stats.paired_comparison(agg[best][dataset]["per_sequence"][metric],
                                  agg[second][dataset]["per_sequence"][metric])
    return {"dataset": dataset, "metric": metric, "best": best, "runner_up": second, **cmp,
            "significant": cmp["p"] is not None and cmp["p"] < stats.ALPHA}


def _cell(cell: dict, metric: str, bold: bool) -> str:
    s = _fmt(cell[metric], bold)
    ci = cell.get(f"{metric}_ci")
    return s if ci is None or s == "—" else f"{s} [{ci[0]:.2f}, {ci[1]:.2f}]"


def metric_table(agg: dict, methods: list[str], datasets: list[str], extra: dict | None = None) -> list[str]:
    """Markdown rows: one line per method, ATE / RTE per dataset as mean [95 % interval]; the
    lowest mean of a column is bold only where it beats the runner-up significantly (paired
    Wilcoxon, p < 0.05), and a line under the table says which columns have no significant best.
    ``extra`` = ``{"columns": [...], "cells": {method: [...]}}`` appends columns (model size, cost)."""
    extra = extra or {"columns": [], "cells": {}}
    header = ("| method | " + " | ".join(f"{d} ATE | {d} RTE" for d in datasets)
              + "".join(f" | {c}" for c in extra["columns"]) + " |")
    sep = "|---|" + "---:|---:|" * len(datasets) + "---:|" * len(extra["columns"])
    tests = {(d, m): best_test(agg, methods, d, m) for d in datasets for m in METRICS}
    lines = [header, sep]
    for x in methods:
        cells = []
        for d in datasets:
            cell = agg.get(x, {}).get(d)
            if cell is None:
                cells += ["—", "—"]
                continue
            for m in METRICS:
                t = tests[(d, m)]
                cells.append(_cell(cell, m, t is not None and t["significant"] and t["best"] == x))
        cells += extra["cells"].get(x, ["—"] * len(extra["columns"]))
        lines.append(f"| {x} | " + " | ".join(cells) + " |")
    unsure = [t for t in tests.values() if t is not None and not t["significant"]]
    if unsure:
        lines += ["", "No bold (best not significantly better than the runner-up, paired Wilcoxon p >= 0.05 or "
                  "untestable): " + "; ".join(f"{t['dataset']} {t['metric'].upper()} ({t['best']} vs {t['runner_up']}, "
                                             f"{_p(t)})" for t in unsure) + "."]
    if any(c.get(f"{m}_ci") is None and math.isfinite(c[m]) for per in agg.values() for c in per.values()
           for m in METRICS):
        lines += ["", "Cells without an interval rest on one sequence: no interval can be given."]
    return lines


def _p(cmp: dict) -> str:
    if cmp["p"] is None:
        return "no shared sequence"
    s = f"p = {cmp['p']:.3g}, {cmp['pairs']} pair{'s' if cmp['pairs'] != 1 else ''}"
    return s + " (too few for the test to have power)" if cmp["low_power"] else s


def paired_table(agg: dict, reference: str, datasets: list[str]) -> tuple[list[str], list[dict]]:
    """``reference`` against every other method, per dataset and metric: wins/losses on shared
    sequences and the two-sided Wilcoxon signed-rank p-value. Returns markdown lines and records."""
    records = []
    for other, per in agg.items():
        if other == reference:
            continue
        for d in datasets:
            if d not in agg[reference] or d not in per:
                continue
            for m in METRICS:
                cmp = stats.paired_comparison(agg[reference][d]["per_sequence"][m], per[d]["per_sequence"][m])
                records.append({"method": reference, "other": other, "dataset": d, "metric": m, **cmp})
    if not records:
        return [], records
    lines = [(f"| {reference} vs | dataset | metric | pairs | wins / losses / ties | mean difference (m) | "
              "Wilcoxon p (two-sided) |"), "|---|---|---|---:|---:|---:|---:|"]
    for r in records:
        p = "—" if r["p"] is None else f"{r['p']:.3g}" + (" (low power)" if r["low_power"] else "")
        lines.append(f"| {r['other']} | {r['dataset']} | {r['metric'].upper()} | {r['pairs']} | "
                     f"{r['wins']} / {r['losses']} / {r['ties']} | {_fmt(r['mean_diff'])} | {p} |")
    if any(r["low_power"] for r in records):
        lines += ["", (f"With fewer than {stats.MIN_PAIRS_FOR_POWER} pairs the signed-rank test has little power "
                       "(with 5 pairs the smallest two-sided p is 0.0625); the exact p is printed.")]
    return lines, records


def statistics(rows: list[dict]) -> dict:
    """What ``results.json`` carries beside the rows: the main table's intervals, the paired
    comparisons of X-IONet against every other method and the best-vs-runner-up tests."""
    main = aggregate(rows, "main")
    datasets = list(dict.fromkeys(r["dataset"] for r in rows if r.get("group") == "main"))
    cells = {x: {d: {k: c[k] for k in ("n", "ate", "ate_ci", "rte", "rte_ci")} for d, c in per.items()}
             for x, per in main.items()}
    _, paired = paired_table(main, "X-IONet", datasets) if "X-IONet" in main else ([], [])
    best = [t for d in datasets for m in METRICS if (t := best_test(main, list(main), d, m)) is not None]
    return {"seeds": seed_spread(rows),"interval": {"kind": "percentile bootstrap over test sequences", "confidence": stats.CONFIDENCE,
                         "resamples": stats.BOOTSTRAP_RESAMPLES, "seed": stats.BOOTSTRAP_SEED},
            "test": "two-sided Wilcoxon signed-rank on per-sequence paired differences (scipy.stats.wilcoxon)",
            "alpha": stats.ALPHA, "main": cells, "paired": paired, "best": best,
            "ekf_vs_network_only": ekf_against_network_only(rows)}


def method_models(results: dict, method: str) -> list[str]:
    """The trained models (labels of ``results["models"]``) a main-table method runs."""
    mapping = results.get("method_models") or {}
    if method in mapping:
        return list(mapping[method])
    return [method] if method in results.get("models", {}) else []


def model_columns(results: dict, methods: list[str]) -> dict:
    """Parameters, FLOPs per window, training time and optimiser steps of each method's models,
    and how fast the method scored its test sequences through the EKF (seconds of IMU per
    second of wall time, one scoring worker, sequences in lockstep units; ``—`` for results
    that predate it).

    A routed method (X-IONet) counts the parameters of its classifier and all experts, the FLOPs
    of the classifier plus the costliest expert (one expert runs per window), the sum of their
    training times, and lists each model's steps."""
    models = results.get("models", {})
    speed: dict[str, list[float]] = {}
    for r in first_seed_rows(results):
        if r.get("group") == "main" and r.get("duration_s") and r.get("seconds"):
            acc = speed.setdefault(r["method"], [0.0, 0.0])
            acc[0] += r["duration_s"]
            acc[1] += r["seconds"]
    cells = {}
    for x in methods:
        ms = [models[label] for label in method_models(results, x) if label in models]
        if not ms:
            continue
        params = [m.get("parameters") for m in ms]
        flops = [m.get("flops_per_window") for m in ms]
        clf = [m.get("flops_per_window") for label, m in zip(method_models(results, x), ms) if label == "classifier"]
        experts = [f for label, f in zip(method_models(results, x), flops) if label != "classifier"]
        per_window = (sum(clf) + max(experts)) if None not in flops and experts else None
        steps = [_steps(m) for m in ms]
        cells[x] = [
            "—" if None in params else f"{sum(params):,}",
            "—" if per_window is None else f"{per_window / 1e6:.2f}",
            f"{sum(m.get('seconds', 0.0) for m in ms):.0f}",
            "—" if None in steps else " / ".join(str(k) for k in steps),
            f"{speed[x][0] / speed[x][1]:.0f}x" if x in speed else "—",
        ]
    return {"columns": ["parameters", "MFLOPs / window", "training (s)", "steps", "scoring (x real time)"],
            "cells": cells}


def _steps(model: dict) -> int | None:
    hist = [h for h in (model.get("history") or []) if isinstance(h, dict)]
    if not hist or any("steps" not in h for h in hist):
        return None
    return int(sum(h["steps"] for h in hist))


def budget_lines(results: dict) -> list[str]:
    """How the training budgets compare: the suite fixes steps (epochs x windows per epoch /
    batch), not wall clock; says whether every model took the same number of steps."""
    t = (results.get("suite") or {}).get("training") or {}
    if not t:
        return []
    cap = t.get("max_windows_per_epoch") or 0
    windows = f"min(its training windows, {cap})" if cap else "all its training windows"
    text = (f"Budgets are matched in optimiser steps, not wall clock: every model trains {t.get('epochs')} epochs of "
            f"{windows} windows in batches of {t.get('batch_size')}")
    steps = {label: _steps(m) for label, m in results.get("models", {}).items()}
    known = {k: v for k, v in steps.items() if v is not None}
    if known and len(set(known.values())) == 1:
        text += f"; every model took {next(iter(known.values()))} steps."
    elif known:
        text += ("; a model whose data has fewer windows than the cap takes fewer steps: "
                 + ", ".join(f"{k} {v}" for k, v in known.items()) + ".")
    else:
        text += "."
    lines = [text, "Training time is wall clock on the machine above (it is reported, not matched)."]
    if "method_models" in results:
        lines.append("X-IONet's columns count its classifier and every expert (FLOPs: classifier + one expert; "
                     "steps: per model).")
    return lines + [""]


def _pinning_lines(m: dict) -> list[str]:
    """The machine facts a reader needs to compare runs (absent in results from older versions)."""
    if "cpu_model" not in m:
        return []
    blas = (m.get("numpy_blas") or {}).get("blas") or {}
    return [(f"- CPU {m.get('cpu_model')}; numpy {m.get('numpy')} (BLAS {blas.get('name')} {blas.get('version')}), "
             f"torch BLAS {m.get('torch_blas')}, scipy {m.get('scipy')}, mujoco {m.get('mujoco')}; deterministic "
             f"algorithms {m.get('deterministic_algorithms')}, float32 matmul precision "
             f"{m.get('float32_matmul_precision')}")]


ROUTING_TARGET = 0.99
"""Share of a real recording's windows that must reach its own platform's expert (issue 15)."""


def window_error_lines(coverage_rows: list[dict]) -> list[str]:
    """The experts' mean displacement error per 1 s test window, overall and per simulated
    carrying mode (what issue 14's per-window targets are stated in); none for older results."""
    rows = [r for r in coverage_rows if r.get("mean_error_m") is not None]
    if not rows:
        return []
    lines = ["## Displacement error per 1 s test window (experts, ground-truth attitude)", "",
             ("Mean norm of the error of each expert's displacement on windows of the test sequences "
              "(every 100 samples), overall and per carrying mode of the simulated phone."), "",
             "| loss | platform | windows | mean error (m) |", "|---|---|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['loss']} | {r['platform']} | {r['windows']} | {r['mean_error_m']:.3f} |")
        if r.get("walking"):
            w = r["walking"]
            lines.append(f"| {r['loss']} | {r['platform']}: walking modes | {w['windows']} | {w['mean_error_m']:.3f} |")
        for mode, m in (r.get("per_mode") or {}).items():
            lines.append(f"| {r['loss']} | {r['platform']}: {mode} | {m['windows']} | {m['mean_error_m']:.3f} |")
    return lines + [""]


def routing_per_sequence(decisions: list[dict]) -> list[str]:
    """Routing accuracy of every scored sequence, worst first (on real recordings a realism gap
    shows up as routing errors, one carrying mode at a time), and how many miss ROUTING_TARGET."""
    scored = [r for r in decisions if r.get("correct") is not None and r.get("windows")]
    if not scored:
        return []
    acc = lambda r: r["correct"] / r["windows"]
    below = [r for r in scored if acc(r) < ROUTING_TARGET]
    alone = lambda r: "—" if r.get("classifier_correct") is None else f"{100.0 * r['classifier_correct'] / r['windows']:.2f} %"
    lines = [f"Per sequence, worst first: {len(below)} of {len(scored)} routed below {100 * ROUTING_TARGET:.0f} %.", "",
             "| dataset | sequence | platform | windows | routed | classifier alone |", "|---|---|---|---:|---:|---:|"]
    for r in sorted(scored, key=lambda r: (acc(r), r["dataset"], r["sequence"])):
        lines.append(f"| {r['dataset']} | {r['sequence']} | {r['platform']} | {r['windows']} | {100.0 * acc(r):.2f} % "
                     f"| {alone(r)} |")
    return lines + [""]


def _workers_text(results: dict) -> str:
    """How the run shared its threads: a suite's workers train and score side by side."""
    workers = int(results.get("suite", {}).get("workers") or 1)
    threads = results.get("stage_threads")
    if workers <= 1 or not threads:
        return ""
    return f"; {workers} workers trained models and scored sequences side by side, {threads} thread(s) each"


def chosen_epoch_row(history: list[dict], chosen_epoch: int | None) -> dict | None:
    """The history row of the epoch ``best.pt`` holds: the checkpoint's own record where the run
    has it; else (older results) the lowest validation displacement error for a regressor, the
    lowest validation loss otherwise (the trainer's default monitor)."""
    if chosen_epoch is not None:
        return next((h for h in history if h.get("epoch") == chosen_epoch), None)
    monitor = "val_disp_error_m" if any(h.get("val_disp_error_m") is not None for h in history) else "val_loss"
    return min((h for h in history if h.get(monitor) is not None and math.isfinite(h[monitor])),
               key=lambda h: h[monitor], default=None)


def worse_than_standing_still(agg: dict, reference: dict) -> list[tuple[str, str, str]]:
    """``(method, dataset, metric)`` of every mean ATE or RTE of ``agg`` at or above the
    standing-still reference's on the same dataset."""
    out = []
    for m, per in agg.items():
        for d, c in per.items():
            ref = reference.get(d)
            for k in METRICS:
                if ref is not None and _finite(c.get(k)) and _finite(ref.get(k)) and c[k] >= ref[k]:
                    out.append((m, d, k))
    return out


def standing_still_lines(rows: list[dict], main: dict, datasets: list[str]) -> list[str]:
    """The report's reference: standing still's ATE/RTE per dataset and the main-table cells
    that do not beat it (empty without reference rows)."""
    ref = aggregate(rows, REFERENCE_GROUP).get(STANDING_STILL, {})
    if not ref:
        return []
    lines = ["### Reference: standing still", "",
             ("An estimate that never leaves its start point (`eval.pipeline.standing_still`). On a walk that stays "
              "in a room it scores a small ATE and RTE: a method must beat it to be tracking at all."), ""]
    lines += metric_table({STANDING_STILL: ref}, [STANDING_STILL], [d for d in datasets if d in ref])
    worse = worse_than_standing_still(main, ref)
    lines += ["", ("Not better than standing still: " + ", ".join(f"{m} on {d} ({k.upper()})" for m, d, k in worse) + "."
                   if worse else "Every main-table cell beats standing still."), ""]
    return lines


DISTANCE_GROUPS = ("main", NETWORK_ONLY_GROUP, "ablation")
"""Rows whose estimated distance the report compares with the true one (with rung c, the
network on the true attitude)."""
WALKS_SHORT = 0.5
"""A method covering less than this share of the true distance is named under the table: its
network predicts far too little motion (under-trained, or collapsed towards the zero predictor,
as TLIO's was until 6614a28: 0.07 network-only)."""


def path_length_ratio(t: np.ndarray, p_est: np.ndarray, p_gt: np.ndarray, step_s: float = 1.0) -> float:
    """Horizontal distance the estimate covers over the true one, both summed over ``step_s``
    steps (steps with a non-finite end on either side left out; NaN without a finite step)."""
    t = np.asarray(t, dtype=float)
    k = np.unique(np.searchsorted(t, np.arange(t[0], t[-1] + 1e-9, step_s)).clip(0, len(t) - 1))
    de = np.linalg.norm(np.diff(np.asarray(p_est, dtype=float)[k, :2], axis=0), axis=1)
    dg = np.linalg.norm(np.diff(np.asarray(p_gt, dtype=float)[k, :2], axis=0), axis=1)
    ok = np.isfinite(de) & np.isfinite(dg)
    return float(de[ok].sum() / dg[ok].sum()) if ok.any() and dg[ok].sum() > 0 else math.nan


def _is_rung_c(row: dict) -> bool:
    return row.get("group") == "ladder" and row["method"] == RUNG_C


def distance_ratios(results: dict, out: Path) -> list[dict]:
    """:func:`path_length_ratio` of every first-seed row of :data:`DISTANCE_GROUPS` and of rung c
    whose trajectory file exists: one record per row (method, dataset, sequence, ratio)."""
    records = []
    for r in first_seed_rows(results):
        f = out / r.get("trajectory", "")
        if not (r.get("group") in DISTANCE_GROUPS or _is_rung_c(r)) or not r.get("trajectory") or not f.is_file():
            continue
        z = np.load(f)
        records.append({"method": r["method"], "dataset": r["dataset"], "sequence": r["sequence"],
                        "ratio": path_length_ratio(z["t"], z["p_est"], z["p_gt"])})
    return records


def distance_ratio_lines(records: list[dict]) -> list[str]:
    """The report's table of :func:`distance_ratios`: mean and range over sequences."""
    if not records:
        return []
    cells: dict = defaultdict(lambda: defaultdict(list))
    for rec in records:
        if _finite(rec["ratio"]):
            cells[rec["method"]][rec["dataset"]].append(rec["ratio"])
    datasets = list(dict.fromkeys(rec["dataset"] for rec in records))
    lines = ["## Distance covered: estimate over ground truth", "",
             ("Horizontal distance of the estimate over the true one, both in 1 s steps (mean and range over "
              "sequences, first seed). Near 1: the estimate moves as far as the truth, whatever its heading. "
              "Well under 1: the network predicts too little motion."), "",
             "| method | " + " | ".join(datasets) + " |", "|---|" + "---:|" * len(datasets)]
    short = []
    for method, per in cells.items():
        row = []
        for ds in datasets:
            v = per.get(ds)
            row.append(f"{np.mean(v):.2f} [{min(v):.2f}-{max(v):.2f}]" if v else "—")
            if v and np.mean(v) < WALKS_SHORT:
                short.append(f"{method} on {ds} ({np.mean(v):.2f})")
        lines.append(f"| {method} | " + " | ".join(row) + " |")
    lines += [""]
    if short:
        lines += [f"Covers less than {WALKS_SHORT:g} of the true distance: " + ", ".join(short) + ".", ""]
    return lines


def render_markdown(results: dict) -> str:
    rows = results["rows"]
    suite = results["suite"]
    datasets = list(dict.fromkeys(r["dataset"] for r in rows))
    lines = [f"# Benchmark `{suite['name']}`", "", suite.get("description", ""), ""]
    t = results.get("timings", {})
    lines += [
        f"- git revision `{results.get('git_revision')}`, xionet-sim {results.get('version')}, seed {results.get('seed')}",
        (f"- machine: {results['machine'].get('platform')}, {results['machine'].get('cpus')} CPUs, torch "
         f"{results['machine'].get('torch')} ({results['machine'].get('torch_threads')} threads)"
         + _workers_text(results)),
        *_pinning_lines(results["machine"]),
        "- time: " + ", ".join(f"{k[:-2]} {v:.0f} s" for k, v in t.items()),
        "",
    ]
    main = aggregate(rows, "main")
    if main:
        lines += ["## Main table (ATE / RTE, metres: mean over test sequences [95 % bootstrap interval])", ""]
        lines += metric_table(main, list(main), datasets, model_columns(results, list(main)))
        lines += [""]
        lines += budget_lines(results)
        spread = seed_spread(rows)
        if spread:
            seeds = results.get("train_seeds") or sorted({r.get("train_seed") for r in rows}, key=str)
            lines += [(f"### Spread across training seeds {', '.join(str(x) for x in seeds)} "
                       "(mean +- std over seeds of each seed's mean over sequences)"), "",
                      "| method | " + " | ".join(f"{d} ATE | {d} RTE" for d in datasets) + " |",
                      "|---|" + "---:|---:|" * len(datasets)]
            for x, per in spread.items():
                cells = []
                for d in datasets:
                    c = per.get(d)
                    cells += (["—", "—"] if c is None else
                              [f"{_fmt(c[m + '_mean'])} +- {_fmt(c[m + '_std'])}" for m in METRICS])
                lines.append(f"| {x} | " + " | ".join(cells) + " |")
            lines += ["", ("The main table's cells average each sequence over the seeds first; the EKF counts, "
                           "plots, classification and coverage are of the first seed."), ""]
        if "X-IONet" in main:
            paired, _ = paired_table(main, "X-IONet", datasets)
            if paired:
                lines += ["### Paired per-sequence comparisons (wins: X-IONet lower)", ""] + paired + [""]
        lines += standing_still_lines(rows, main, datasets)
        counts = {d: max(c["n"] for m in main.values() for dd, c in m.items() if dd == d) for d in datasets}
        lines += ["Sequences per dataset: " + ", ".join(f"{d} {n}" for d, n in counts.items()), ""]
        diverged = [(m, d, c["diverged"]) for m, per in main.items() for d, c in per.items() if c["diverged"]]
        if diverged:
            lines += ["Diverged runs (excluded from means): " + ", ".join(f"{m} on {d}: {k}" for m, d, k in diverged), ""]
        fixed = [label for label, m in results.get("models", {}).items() if m.get("fixed_covariance")]
        if fixed:
            note = ("Models without a covariance head use a fixed covariance calibrated on validation windows: "
                    f"{', '.join(fixed)}.")
            lines += [note, ""]
    lad = ladder(rows)
    if lad:
        lines += ["## Oracle ladder (ATE / RTE, metres; mean and range over test sequences)", "",
                  ("Each rung adds one thing the real pipeline lacks; the step that adds the most error names "
                   "where the pipeline's error comes from."), "",
                  "| dataset | rung | ATE | ATE range | RTE | sequences | failed |", "|---|---|---:|---:|---:|---:|---:|"]
        for ds, rungs in lad.items():
            for r in rungs:
                lines.append(f"| {ds} | {r['method']} | {_fmt(r['ate'])} | {_fmt(r['ate_min'])}-{_fmt(r['ate_max'])} | "
                             f"{_fmt(r['rte'])} | {r['n']} | {r['failed']} |")
        lines += [""]
        for ds, rungs in lad.items():
            w = worst_step(rungs)
            if w is not None:
                cause = step_cause(w[0], w[2])
                lines.append(f"- {ds}: the largest step is rung {w[0]['method']!r} (+{w[1]:.2f} m ATE): {cause}.")
        lines += [""]
    lines += ekf_against_network_only_lines(ekf_against_network_only(rows))
    lines += distance_ratio_lines(results.get("distance_ratios", []))
    ekf_rows = [r for r in first_seed_rows(results) if isinstance(r.get("ekf"), dict)]
    if ekf_rows:
        lines += ["## EKF update counts (summed over test sequences)", "",
                  "| method | dataset | accepted | gated | invalid | forced | ungated | recoveries | diverged | clipped samples |",
                  "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
        sums: dict = defaultdict(lambda: defaultdict(int))
        for r in ekf_rows:
            e, key = r["ekf"], (r["method"], r["dataset"])
            for f in ("accepted", "rejected_gating", "rejected_invalid", "forced", "ungated", "recoveries",
                      "clipped_samples"):
                sums[key][f] += int(e.get(f, 0) or 0)
            sums[key]["diverged"] += int(bool(e.get("diverged")))
        for (m, d), c in sums.items():
            lines.append(f"| {m} | {d} | {c['accepted']} | {c['rejected_gating']} | {c['rejected_invalid']} | "
                         f"{c['forced']} | {c['ungated']} | {c['recoveries']} | {c['diverged']} | {c['clipped_samples']} |")
        lines += ["", ("Clipped samples: IMU samples with an accelerometer axis at its range (the device's "
                       "`accel_range`); the filter propagates their blocks with `clip_accel_var` added to the accel "
                       "noise."), ""]
    for group, title in (("ablation", "Ablations (X-IONet variants)"), ("joint", "Experts vs one joint model"),
                         ("cross_platform", "Pedestrian expert on quadruped data"),
                         ("sim_to_real", "Sim-to-real"), ("coverage", "TLIO-loss experts through the EKF")):
        agg = aggregate(rows, group)
        if not agg:
            continue
        ref = {"X-IONet": main["X-IONet"]} if "X-IONet" in main else {}
        lines += [f"## {title}", ""]
        lines += metric_table({**ref, **agg}, list(ref) + list(agg), datasets)
        lines += [""]
    lines += sim_to_real.report_lines(rows)
    if results.get("classification"):
        per = defaultdict(lambda: [0, 0, 0, 0])
        for r in results["classification"]:
            if r.get("correct") is not None:
                per[r["platform"]][0] += r["correct"]
                per[r["platform"]][1] += r["windows"]
                if r.get("classifier_correct") is not None:
                    per[r["platform"]][2] += r["classifier_correct"]
                    per[r["platform"]][3] += r["windows"]
        lines += ["## Platform classification (windows routed during the EKF runs)", "",
                  ("Routed: the platform a window went to (the majority of the stream's last "
                   f"{HOLD_S:.0f} s of classifier choices, `models.classifier.RoutingMemory`); "
                   "classifier alone: its own choice for that window."), "",
                  "| platform | windows | routed | classifier alone |", "|---|---:|---:|---:|"]
        for p, (c, n, c_raw, n_raw) in sorted(per.items()):
            alone = f"{100.0 * c_raw / n_raw:.2f} %" if n_raw else "—"
            lines.append(f"| {p} | {n} | {100.0 * c / n:.2f} % | {alone} |")
        lines += [""] + routing_per_sequence(results["classification"])
    if results.get("coverage"):
        lines += ["## Uncertainty: 3-sigma coverage of predicted displacement covariances (test windows)", "",
                  "| loss | platform | windows | coverage x / y / z | mean NEES (ideal 3) |", "|---|---|---:|---|---:|"]
        for r in results["coverage"]:
            cov = " / ".join(f"{100 * v:.1f} %" for v in r["coverage_3sigma"])
            lines.append(f"| {r['loss']} | {r['platform']} | {r['windows']} | {cov} | {r['mean_nees']:.2f} |")
        lines += [""] + window_error_lines(results["coverage"])
    if results.get("models"):
        header = "| model | seconds | epochs | chosen epoch | val loss | val displacement error (m) | val accuracy |"
        lines += ["## Training (the epoch each checkpoint was chosen from)", "", header,
                  "|---|---:|---:|---:|---:|---:|---:|"]
        for label, m in results["models"].items():
            hist = [h for h in (m.get("history") or []) if isinstance(h, dict)]
            best = chosen_epoch_row(hist, m.get("chosen_epoch"))

            def cell(key, fmt, best=best):
                value = None if best is None else best.get(key)
                return "—" if value is None or not math.isfinite(value) else format(value, fmt)

            chosen = "—" if best is None else str(int(best["epoch"]) + 1)
            lines.append(f"| {label} | {m['seconds']:.0f} | {len(hist)} | {chosen} | {cell('val_loss', '.3g')} | "
                         f"{cell('val_disp_error_m', '.3f')} | {cell('val_accuracy', '.4f')} |")
        lines += [""]
    lines += ["## Metric definitions", ""]
    lines += [f"- **{k}**: {v}" for k, v in results.get("metric_definitions", {}).items()]
    paper = ", ".join(f"{k} {a}/{b}" for k, (a, b) in PAPER_TABLE.items())
    lines += ["", (f"For orientation only (GPU-trained, real data, different setting), the paper reports X-IONet "
                   f"ATE/RTE {paper} m."), ""]
    if results.get("notes"):
        lines += ["## Notes", ""] + [f"- {n}" for n in results["notes"]] + [""]
    return "\n".join(lines)


def median_sequence(rows: list[dict], dataset: str) -> tuple[str, str, int]:
    """The test sequence of ``dataset`` on which the first main method (X-IONet) scores its
    median ATE: a typical one, not the first or the best; with that method and the count. A
    sequence the method lost (no finite ATE) counts above every finite one."""
    first = next(r["method"] for r in rows if r["dataset"] == dataset)
    scored = sorted((r["ate"] if _finite(r.get("ate")) else math.inf, r["sequence"]) for r in rows
                     if r["dataset"] == dataset and r["method"] == first)
    return scored[(len(scored) - 1) // 2][1], first, len(scored)


def render_plots(results: dict, out: Path) -> list[Path]:
    """Trajectories (top view) and error over time on each dataset's median sequence (with the
    network on the true attitude, rung c, dashed: how much of the gap is the network's), ATE/RTE
    box plots, the ladder."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seed_rows = first_seed_rows(results)
    rows = [r for r in seed_rows if r.get("group") == "main"]
    written: list[Path] = []
    if not rows:
        return written
    datasets = list(dict.fromkeys(r["dataset"] for r in rows))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    rung_c = [r for r in seed_rows if _is_rung_c(r)]

    fig, axes = plt.subplots(1, len(datasets), figsize=(5 * len(datasets), 4.5), squeeze=False)
    fig2, axes2 = plt.subplots(1, len(datasets), figsize=(5 * len(datasets), 3.5), squeeze=False)
    for ax, ax2, ds in zip(axes[0], axes2[0], datasets):
        seq, by, n = median_sequence(rows, ds)
        drawn_gt = False
        for r in rows + rung_c:
            if r["dataset"] != ds or r["sequence"] != seq or not (out / r.get("trajectory", "")).is_file():
                continue
            z = np.load(out / r["trajectory"])
            if not drawn_gt:
                ax.plot(z["p_gt"][:, 0], z["p_gt"][:, 1], "k-", lw=2, label="ground truth")
                drawn_gt = True
            style = {"ls": "--", "color": "0.45"} if r["method"] == RUNG_C else {}
            ax.plot(z["p_est"][:, 0], z["p_est"][:, 1], lw=1, label=r["method"], **style)
            err = np.linalg.norm(z["p_est"] - z["p_gt"], axis=1)
            ax2.plot(z["t"] - z["t"][0], err, lw=1, label=r["method"], **style)
        ax.set_title(f"{ds}: {seq}\n(median {by} ATE of {n} sequences)", fontsize=9)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.axis("equal")
        ax.legend(fontsize=7)
        ax2.set_title(f"{ds}: {seq}", fontsize=9)
        ax2.set_xlabel("time (s)")
        ax2.set_ylabel("position error (m)")
        ax2.legend(fontsize=7)
    lad = ladder(results["rows"])
    fig3, axes3 = plt.subplots(1, max(1, len(lad)), figsize=(4.5 * max(1, len(lad)), 3.5), squeeze=False)
    for ax, (ds, rungs) in zip(axes3[0], lad.items()):
        names = [r["method"].split(" ", 1)[0] if r["method"].startswith("(") else r["method"] for r in rungs]
        ate = [r["ate"] for r in rungs]
        lo = [max(0.0, a - r["ate_min"]) for a, r in zip(ate, rungs)]
        hi = [max(0.0, r["ate_max"] - a) for a, r in zip(ate, rungs)]
        ax.bar(range(len(rungs)), ate, yerr=[lo, hi], capsize=3, color="tab:blue")
        ax.set_xticks(range(len(rungs)), names, rotation=30, fontsize=7)
        ax.set_ylabel("ATE (m)")
        ax.set_title(f"{ds}: oracle ladder", fontsize=9)
    for f, name in ((fig, "trajectories.png"), (fig2, "error_over_time.png"), (fig3, "ladder.png")):
        f.tight_layout()
        with atomic_path(out / name, ".png") as tmp:
            f.savefig(tmp, dpi=110, format="png")
        plt.close(f)
        written.append(out / name)

    fig, axes = plt.subplots(2, len(datasets), figsize=(5 * len(datasets), 7), squeeze=False)
    for col, ds in enumerate(datasets):
        for row_i, metric in enumerate(("ate", "rte")):
            data = [[r[metric] for r in rows if r["dataset"] == ds and r["method"] == m and math.isfinite(r[metric])]
                    for m in methods]
            ax = axes[row_i][col]
            ax.boxplot([d if d else [np.nan] for d in data], tick_labels=methods)
            ax.set_title(f"{ds} {metric.upper()} (m)")
            ax.tick_params(axis="x", labelrotation=30, labelsize=7)
    fig.tight_layout()
    with atomic_path(out / "ate_rte_boxplots.png", ".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    written.append(out / "ate_rte_boxplots.png")
    return written


def write_report(results: dict, out: str | Path) -> list[Path]:
    out = Path(out)
    results["statistics"] = statistics(results["rows"])
    results["distance_ratios"] = distance_ratios(results, out)
    write_json_atomic(out / RESULTS_JSON, results)
    with atomic_path(out / RESULTS_MD) as tmp:
        tmp.write_text(render_markdown(results))
    return [out / RESULTS_JSON, out / RESULTS_MD, *render_plots(results, out)]


def rerender(out: str | Path) -> list[Path]:
    """Rebuild ``results.md`` and plots from ``results.json`` without running anything."""
    out = Path(out)
    path = out / RESULTS_JSON
    if not path.is_file():
        raise BenchmarkError(f"{path}: no such file (run 'xionet-sim bench' first)")
    try:
        results = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise BenchmarkError(f"{path}: not valid UTF-8 JSON ({exc})") from None
    if not isinstance(results, dict):
        raise BenchmarkError(f"{path}: expected a JSON object, got {type(results).__name__}")
    for required in ("suite", "rows", "machine"):
        if required not in results:
            raise BenchmarkError(f"{path}: field '{required}' missing")
    return write_report(results, out)
