"""A ranking you can trust: bootstrap intervals, paired Wilcoxon comparisons, significance-gated
bold, model cost columns, and the run-time pinning (threads, deterministic kernels) the harness
claims, tested on crafted rows and a tiny trainer run (no suite)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from helpers import make_training_store

from xionet_sim.data.dataset import WindowDataset
from xionet_sim.data.windows import WindowSpec
from xionet_sim.eval import stats
from xionet_sim.eval.benchmark import DEFAULT_THREADS, machine, pinned_runtime
from xionet_sim.eval.report import aggregate, best_test, render_markdown, write_report
from xionet_sim.train.checkpoint import read_checkpoint
from xionet_sim.train.config import TrainConfig
from xionet_sim.train.trainer import train


def _rows(per_method: dict[str, list[float]], dataset: str = "sim-go2") -> list[dict]:
    """Main-table rows with the given per-sequence ATEs (RTE = ATE / 2)."""
    return [{"method": m, "dataset": dataset, "sequence": f"s{k}", "platform": "quadruped", "ate": float(a),
             "rte": float(a) / 2, "drift_pct": 1.0, "group": "main", "trajectory": "none.npz", "diverged": False}
            for m, ates in per_method.items() for k, a in enumerate(ates)]


def _results(rows: list[dict], **extra) -> dict:
    return {"suite": {"name": "t", "description": "d"}, "rows": rows, "machine": {"platform": "x", "cpus": 2},
            "timings": {"total_s": 1.0}, "models": {}, "metric_definitions": {}, **extra}


def _main_section(md: str) -> str:
    return md.split("## Main table")[1].split("###")[0]


def test_bootstrap_interval_contains_the_mean_and_shrinks_with_more_sequences():
    rng = np.random.default_rng(1)
    few, many = rng.lognormal(0.5, 0.6, 5), rng.lognormal(0.5, 0.6, 80)
    lo5, hi5 = stats.bootstrap_ci(few)
    lo80, hi80 = stats.bootstrap_ci(many)
    assert lo5 < few.mean() < hi5 and lo80 < many.mean() < hi80
    assert hi80 - lo80 < 0.5 * (hi5 - lo5)
    assert stats.bootstrap_ci(few) == (lo5, hi5)  # seeded: same values, same interval
    assert stats.bootstrap_ci([3.0]) is None and stats.bootstrap_ci([3.0, float("nan")]) is None
    # in the aggregate: one sequence has no interval, and the report says so
    agg = aggregate(_rows({"X-IONet": [1.0], "TLIO": [2.0]}), "main")
    assert agg["X-IONet"]["sim-go2"]["ate_ci"] is None
    md = render_markdown(_results(_rows({"X-IONet": [1.0], "TLIO": [2.0]})))
    assert "| X-IONet | 1.00 | 0.50 |" in md and "rest on one sequence: no interval" in md


def test_clear_winner_is_bold_and_significant():
    rng = np.random.default_rng(2)
    base = rng.uniform(2.0, 6.0, 10)
    rows = _rows({"X-IONet": base, "TLIO": base * 1.5 + 0.2, "RoNIN-ResNet": base * 2.0})
    agg = aggregate(rows, "main")
    t = best_test(agg, list(agg), "sim-go2", "ate")
    assert t["best"] == "X-IONet" and t["runner_up"] == "TLIO" and t["significant"]
    assert t["wins"] == 10 and t["losses"] == 0 and t["p"] < 0.05
    cell = agg["X-IONet"]["sim-go2"]
    md = render_markdown(_results(rows))
    main = _main_section(md)
    assert f"**{cell['ate']:.2f}** [{cell['ate_ci'][0]:.2f}, {cell['ate_ci'][1]:.2f}]" in main
    assert main.count("**") == 4 and "No bold" not in main  # ATE and RTE of X-IONet, nothing else
    assert "| TLIO | sim-go2 | ATE | 10 | 10 / 0 / 0 |" in md  # the paired table


def test_noisy_tie_gets_no_bold_and_says_why():
    rng = np.random.default_rng(3)
    a = rng.uniform(2.0, 6.0, 10)
    b = a + rng.normal(0.0, 1.0, 10)  # same method plus noise: a tie
    rows = _rows({"X-IONet": a, "TLIO": b})
    agg = aggregate(rows, "main")
    t = best_test(agg, list(agg), "sim-go2", "ate")
    assert t["p"] >= 0.05 and not t["significant"]
    md = render_markdown(_results(rows))
    assert "**" not in _main_section(md)
    assert "No bold" in md and "sim-go2 ATE" in md


def test_paired_comparison_counts_and_low_power():
    cmp = stats.paired_comparison({"a": 1.0, "b": 2.0, "c": 3.0, "d": 5.0}, {"a": 2.0, "b": 2.0, "c": 4.0, "x": 9.0})
    assert (cmp["pairs"], cmp["wins"], cmp["losses"], cmp["ties"]) == (3, 2, 0, 1)  # only shared sequences
    assert cmp["low_power"] and 0 < cmp["p"] <= 1
    assert stats.paired_comparison({"a": 1.0}, {"a": 1.0})["p"] == 1.0
    assert stats.paired_comparison({"a": 1.0}, {"b": 1.0})["p"] is None
    from scipy.stats import wilcoxon

    d = [-1.0, -2.0, -3.0, -4.0, 5.5]
    cmp = stats.paired_comparison({str(k): v for k, v in enumerate(d)}, {str(k): 0.0 for k in range(5)})
    assert cmp["p"] == pytest.approx(wilcoxon(d).pvalue) and cmp["low_power"]  # scipy's exact p, printed


def test_results_json_carries_intervals_and_p_values(tmp_path):
    rng = np.random.default_rng(4)
    base = rng.uniform(2.0, 6.0, 8)
    rows = _rows({"X-IONet": base, "TLIO": base + 1.0})
    results = _results(rows)
    write_report(results, tmp_path)
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["rows"] == json.loads(json.dumps(rows))  # rows as they were
    st = saved["statistics"]
    lo, hi = st["main"]["X-IONet"]["sim-go2"]["ate_ci"]
    assert lo < base.mean() < hi and st["interval"]["confidence"] == 0.95
    paired = {(r["other"], r["metric"]): r for r in st["paired"]}
    assert paired[("TLIO", "ate")]["wins"] == 8 and paired[("TLIO", "ate")]["p"] < 0.05
    assert {(b["metric"], b["best"], b["significant"]) for b in st["best"]} == {("ate", "X-IONet", True),
                                                                                 ("rte", "X-IONet", True)}


def test_main_table_shows_model_cost_and_budget():
    hist = [{"epoch": e, "steps": 40, "val_loss": 1.0} for e in range(3)]
    models = {"classifier": {"seconds": 10.0, "parameters": 1000, "flops_per_window": 2_000_000, "history": hist},
              "expert/pedestrian": {"seconds": 20.0, "parameters": 5000, "flops_per_window": 9_000_000, "history": hist},
              "expert/quadruped": {"seconds": 30.0, "parameters": 5000, "flops_per_window": 9_000_000,
                                   "history": hist[:2]},
              "TLIO": {"seconds": 5.0, "parameters": 7000, "flops_per_window": 3_000_000, "history": hist}}
    rows = _rows({"X-IONet": [1.0, 2.0], "TLIO": [2.0, 3.0]})
    for r in rows:  # 120 s sequences scored in 2 s (X-IONet) and 1 s (TLIO) each
        r.update(duration_s=120.0, seconds=2.0 if r["method"] == "X-IONet" else 1.0)
    results = _results(rows, models=models,
                       method_models={"X-IONet": ["classifier", "expert/pedestrian", "expert/quadruped"],
                                      "TLIO": ["TLIO"]},
                       suite={"name": "t", "training": {"epochs": 3, "max_windows_per_epoch": 5000, "batch_size": 128}})
    md = render_markdown(results)
    assert "| parameters | MFLOPs / window | training (s) | steps | scoring (x real time) |" in md
    assert "| 11,000 | 11.00 | 60 | 120 / 120 / 80 | 60x |" in md  # params: all; FLOPs: classifier + one expert
    assert "| 7,000 | 3.00 | 5 | 120 | 120x |" in md
    assert "matched in optimiser steps, not wall clock" in md and "expert/quadruped 80" in md


def test_pinned_runtime_pins_and_restores():
    before = (torch.get_num_threads(), torch.are_deterministic_algorithms_enabled(),
              torch.get_float32_matmul_precision())
    with pinned_runtime(1):
        assert torch.get_num_threads() == 1 and torch.are_deterministic_algorithms_enabled()
        assert torch.get_float32_matmul_precision() == "highest"
        m = machine()
        assert m["torch_threads"] == 1 and m["deterministic_algorithms"] and m["float32_matmul_precision"] == "highest"
        assert m["numpy"] == np.__version__ and m["mujoco"] and m["cpu_model"] and "numpy_blas" in m
        md = render_markdown(_results(_rows({"X-IONet": [1.0]}), machine=m))
        assert f"CPU {m['cpu_model']}" in md and "float32 matmul precision highest" in md and m["torch_blas"]
    assert (torch.get_num_threads(), torch.are_deterministic_algorithms_enabled(),
            torch.get_float32_matmul_precision()) == before
    assert DEFAULT_THREADS == 2


@pytest.fixture(scope="module")
def tiny_store(tmp_path_factory):
    return make_training_store(tmp_path_factory.mktemp("data") / "store")


THREAD_TOLERANCE = 1e-4
"""Relative tolerance the report claims between runs with different thread counts (validation loss)."""


def _train_pinned(store, out, threads: int):
    cfg = TrainConfig(model="xionet", preset="cpu", overrides={"d_model": 16, "d_ff": 32, "e_layers": 1},
                      data=(str(store.root),), epochs=2, batch_size=16,
                      max_windows_per_epoch=32, val_stride=100, lr=1e-3, seed=5)
    datasets = (WindowDataset(store, "train", spec=WindowSpec(stride=10), augment=cfg.augment, seed=cfg.seed),
                WindowDataset(store, "val", spec=WindowSpec(stride=100)))
    with pinned_runtime(threads):
        return train(cfg, out, progress=False, datasets=datasets)


def _strip_time(history):
    return [{k: v for k, v in h.items() if k != "time_s"} for h in history]


def test_training_under_the_pinned_runtime_is_reproducible(tiny_store, tmp_path):
    """Same process, same threads: identical weights and history (bit for bit; only the wall
    time differs). One vs two threads: validation loss within THREAD_TOLERANCE."""
    a = _train_pinned(tiny_store, tmp_path / "a", 1)
    b = _train_pinned(tiny_store, tmp_path / "b", 1)
    sa, sb = read_checkpoint(a.last_checkpoint)["state_dict"], read_checkpoint(b.last_checkpoint)["state_dict"]
    assert sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)
    assert _strip_time(a.history) == _strip_time(b.history) and a.history[0]["steps"] == 2
    c = _train_pinned(tiny_store, tmp_path / "c", 2)
    for ha, hc in zip(a.history, c.history):
        assert hc["val_loss"] == pytest.approx(ha["val_loss"], rel=THREAD_TOLERANCE, abs=1e-7)
        assert hc["val_disp_error_m"] == pytest.approx(ha["val_disp_error_m"], rel=THREAD_TOLERANCE)
    # and it trained: the loss moved between epochs
    assert a.history[0]["val_loss"] != a.history[1]["val_loss"]


def test_threads_setting_reaches_run_suite(tmp_path, monkeypatch, capsys):
    """``bench --threads N --seeds K`` reach run_suite; the suite's ``threads`` is validated."""
    from xionet_sim.cli import main as cli_main
    from xionet_sim.errors import BenchmarkError
    from xionet_sim.eval import benchmark
    from xionet_sim.eval.suite import ModelSpec, SimDataset, Suite

    seen = {}

    def fake_run_suite(suite, out, progress=True, threads=None, seeds=1):
        seen.update(suite=suite.name, threads=threads, seeds=seeds)
        (out / "results.md").parent.mkdir(parents=True, exist_ok=True)
        (out / "results.md").write_text("table")

    monkeypatch.setattr(benchmark, "run_suite", fake_run_suite)
    out = str(tmp_path / "r")
    assert cli_main(["bench", "quick", "--threads", "1", "--seeds", "3", "--out", out, "--no-progress"]) == 0
    assert seen == {"suite": "quick", "threads": 1, "seeds": 3} and "table" in capsys.readouterr().out
    with pytest.raises(BenchmarkError, match="'threads'"):
        Suite(name="x", sim=[SimDataset("a", "go2")], expert=ModelSpec("xionet"), threads=-1)


def test_seed_spread_and_per_sequence_means():
    rows = []
    for seed, shift in ((0, 0.0), (1, 1.0), (2, 2.0)):
        rows += [{**r, "train_seed": seed} for r in _rows({"X-IONet": [1.0 + shift, 3.0 + shift], "TLIO": [5.0, 7.0]})]
    agg = aggregate(rows, "main")
    cell = agg["X-IONet"]["sim-go2"]
    assert cell["n"] == 2 and cell["per_sequence"]["ate"] == {"s0": 2.0, "s1": 4.0} and cell["ate"] == 3.0
    from xionet_sim.eval.report import seed_spread

    sp = seed_spread(rows)["X-IONet"]["sim-go2"]
    assert sp["seeds"] == [0, 1, 2] and sp["ate_mean"] == pytest.approx(3.0) and sp["ate_std"] == pytest.approx(1.0)
    assert seed_spread(rows)["TLIO"]["sim-go2"]["ate_std"] == 0.0
    assert seed_spread(_rows({"X-IONet": [1.0, 2.0]})) == {}
    md = render_markdown(_results(rows, train_seeds=[0, 1, 2]))
    assert "### Spread across training seeds 0, 1, 2" in md and "| X-IONet | 3.00 +- 1.00 | 1.50 +- 0.50 |" in md


def test_run_suite_with_seeds_retrains_per_seed_and_combines(tmp_path, monkeypatch):
    """--seeds N: one run per training seed (suite seed + k) into the same cache, rows tagged
    with their seed, one combined report written at the end."""
    from xionet_sim.eval import benchmark
    from xionet_sim.eval.suite import ModelSpec, SimDataset, Suite

    calls = []

    def fake(suite, out, log, progress, write=True):
        calls.append((suite.seed, write, torch.get_num_threads()))
        rows = _rows({"X-IONet": [1.0 + suite.seed, 2.0 + suite.seed], "TLIO": [3.0, 4.0]})
        return _results(rows, seed=suite.seed, notes=["n"], timings={"total_s": 2.0},
                        models={"TLIO": {"seconds": 1.0, "history": []}})

    monkeypatch.setattr(benchmark, "_run_suite", fake)
    suite = Suite(name="x", seed=7, sim=[SimDataset("a", "go2")], expert=ModelSpec("xionet"))
    res = benchmark.run_suite(suite, tmp_path, log=lambda m: None, threads=1, seeds=3)
    assert calls == [(7, False, 1), (8, False, 1), (9, False, 1)]
    assert res["train_seeds"] == [7, 8, 9] and {r["train_seed"] for r in res["rows"]} == {7, 8, 9}
    assert set(res["models"]) == {"TLIO", "TLIO @seed 8", "TLIO @seed 9"} and res["timings"]["total_s"] == 6.0
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["statistics"]["seeds"]["X-IONet"]["sim-go2"]["ate_std"] == pytest.approx(1.0)
    assert "Spread across training seeds 7, 8, 9" in (tmp_path / "results.md").read_text()
    with pytest.raises(Exception, match="seeds"):
        benchmark.run_suite(suite, tmp_path, seeds=0)


def test_routing_is_reported_per_sequence_worst_first():
    """Issue 15: routing on every real recording, worst first, with the count below 99 %."""
    decisions = [{"dataset": "tyrex", "sequence": "running_pocket_1", "platform": "pedestrian", "windows": 200,
                  "correct": 92, "classifier_correct": 84, "mean_confidence": 0.7},
                 {"dataset": "tyrex", "sequence": "texting_1", "platform": "pedestrian", "windows": 100,
                  "correct": 100, "mean_confidence": 0.99},
                 {"dataset": "sim-go2", "sequence": "go2_00001", "platform": "quadruped", "windows": 50,
                  "correct": None, "mean_confidence": 0.9}]
    md = render_markdown(_results(_rows({"X-IONet": [1.0]}), classification=decisions))
    section = md.split("## Platform classification")[1].split("\n## ")[0]
    assert "1 of 2 routed below 99 %" in section
    assert section.index("running_pocket_1") < section.index("texting_1") and "go2_00001" not in section
    # routed and the classifier's own choices (results from before the latter was kept: a dash)
    assert "| tyrex | running_pocket_1 | pedestrian | 200 | 46.00 % | 42.00 % |" in section
    assert "| tyrex | texting_1 | pedestrian | 100 | 100.00 % | — |" in section
    assert "| pedestrian | 300 | 64.00 % | 42.00 % |" in section
