"""The benchmark harness end to end on a tiny suite: data, training, EKF pipeline, report, cache,
and the Odometry-v0 environment agreeing with the harness."""

import json
import time

import gymnasium as gym
import numpy as np
import pytest

from xionet_sim.eval.suite import Experiments, ModelSpec, RealDataset, SimDataset, Suite, Training


def tiny_suite(**changes) -> Suite:
    base = {
        "name": "tiny",
        "description": "harness test",
        "sim": [SimDataset("sim-ped", "pedestrian", sequences=6, duration=15.0, imu="phone", seed=5)],
        "real": [RealDataset("absent", "tyrex", "/nonexistent/tyrex")],
        "expert": ModelSpec("xionet", "cpu"),
        "baselines": [ModelSpec("ronin_resnet", "cpu", loss="mse", label="RoNIN-ResNet")],
        "training": Training(epochs=1, max_windows_per_epoch=128, max_val_windows=64, batch_size=32, lr=1e-3,
                             stride=20, random_yaw=False, device="cpu"),
        "ekf": {"update_every": 20},
        "experiments": Experiments(ablations=["no_ekf"], max_test_sequences=1),
    }
    base.update(changes)
    return Suite(**base)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    from xionet_sim.eval.benchmark import run_suite

    out = tmp_path_factory.mktemp("bench")
    t0 = time.perf_counter()
    results = run_suite(tiny_suite(), out, log=lambda m: None, progress=False)
    return out, results, time.perf_counter() - t0


def test_report_written_with_every_piece(tiny_run):
    out, results, _ = tiny_run
    from xionet_sim.eval.report import LADDER

    for name in ("results.json", "results.md", "trajectories.png", "ate_rte_boxplots.png", "error_over_time.png",
                 "ladder.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    methods = {r["method"] for r in results["rows"]}
    # the oracle ladder runs by default, with every baseline's rung (d): the network alone; and
    # the floor of every test sequence, standing still
    assert methods == {"X-IONet", "RoNIN-ResNet", "RoNIN-ResNet w/o EKF", "standing still", *LADDER}
    still = [r for r in results["rows"] if r["method"] == "standing still"]
    assert still and all(r["group"] == "reference" and r["ate"] > 0 for r in still)
    for r in results["rows"]:
        # a diverged filter is stopped and scored as failed (NaN), never as a finite absurd number
        assert (np.isfinite(r["ate"]) and np.isfinite(r["rte"]) and r["ate"] >= 0) or (
            r["diverged"] and r["ekf"]["diverged"])
        assert r["dataset"] == "sim-ped"
    assert any("absent" in n and "not found" in n for n in results["notes"])
    assert results["models"]["RoNIN-ResNet"]["fixed_covariance"] is True
    assert results["models"]["expert/pedestrian"]["fixed_covariance"] is False
    saved = json.loads((out / "results.json").read_text())
    assert saved["git_revision"] and saved["machine"]["cpus"] and saved["timings"]["total_s"] > 0
    md = (out / "results.md").read_text()
    assert "## Main table" in md and "X-IONet" in md and "Metric definitions" in md
    assert "### Reference: standing still" in md
    assert "## Oracle ladder" in md and "the largest step is rung" in md and "## EKF update counts" in md and "clipped samples |" in md
    versus = {r["method"]: r for r in saved["statistics"]["ekf_vs_network_only"]}
    assert set(versus) == {"X-IONet", "RoNIN-ResNet"} and all(r["pairs"] == 1 for r in versus.values())
    alone = next(r for r in results["rows"] if r["method"] == "RoNIN-ResNet w/o EKF")
    assert versus["RoNIN-ResNet"]["network_only_ate"] == pytest.approx(alone["ate"])
    assert alone["group"] == "network_only" and "## The EKF against the network alone, per model" in md
    assert all(m["chosen_epoch"] == 0 for m in results["models"].values())  # one epoch: the first
    assert "| chosen epoch |" in md
    for rung in LADDER[:3]:  # (a0), (a1) and (a) on every simulated test sequence
        oracle = [r for r in results["rows"] if r["method"] == rung]
        assert oracle and all(r["ekf"]["accepted"] > 0 and not r["ekf"]["diverged"] for r in oracle), rung


def test_rerun_uses_cache_and_gives_same_numbers(tiny_run):
    from xionet_sim.eval.benchmark import run_suite

    out, first, seconds = tiny_run
    t0 = time.perf_counter()
    again = run_suite(tiny_suite(), out, log=lambda m: None, progress=False)
    assert time.perf_counter() - t0 < seconds
    key = lambda rows: sorted((r["method"], r["sequence"], repr(r["ate"]), repr(r["rte"])) for r in rows)  # NaN-safe
    assert key(again["rows"]) == key(first["rows"])


def test_changed_stage_is_redone(tiny_run, tmp_path):
    """A different EKF setting re-runs the evaluations but none of the training."""
    from xionet_sim.eval.benchmark import run_suite

    out, _, _ = tiny_run
    logs = []
    run_suite(tiny_suite(ekf={"update_every": 40}), out, log=logs.append, progress=False)
    assert not any(m.startswith("[train]") and "cached" not in m for m in logs)
    assert any(m.startswith("[eval") for m in logs)


def test_workers_change_the_wall_time_not_the_numbers(tmp_path):
    """A suite's ``workers`` = 2 trains its models, then scores its sequences, two at a time in
    separate processes, each pinned to threads // workers: the checkpoints and every score equal
    those of one worker on that many threads, bit for bit. The data are a test-only set beside
    a training-only set (``splits``), as the quick suite has them."""
    import shutil

    import torch

    from xionet_sim.eval.benchmark import run_suite
    from xionet_sim.train.checkpoint import read_checkpoint

    sim = [SimDataset("sim-ped", "pedestrian", sequences=2, duration=15.0, imu="phone", seed=5, splits=[0.0, 0.0, 1.0]),
           SimDataset("sim-ped-train", "pedestrian", sequences=4, duration=15.0, imu="phone", seed=6,
                      splits=[0.5, 0.5, 0.0])]
    runs = {}
    for workers, threads in ((2, 2), (1, 1)):
        run = tmp_path / f"w{workers}"
        if workers == 1:  # the same stores, not made again
            shutil.copytree(tmp_path / "w2" / "cache" / "data", run / "cache" / "data")
        logs = []
        res = run_suite(tiny_suite(workers=workers, sim=sim), run, log=logs.append, progress=False, threads=threads)
        assert sum("(worker, 1 thread(s))" in m for m in logs) == (2 if workers == 2 else 0)
        assert all(m["threads"] == 1 for m in res["models"].values())
        assert {r["dataset"] for r in res["rows"]} == {"sim-ped"}  # the training-only set has nothing to score
        runs[workers] = (run, res)
    key = lambda rows: sorted((r["method"], r["sequence"], repr(r["ate"]), repr(r["rte"]), repr(r["drift_pct"]))
                              for r in rows)
    (r2, res2), (r1, res1) = runs[2], runs[1]
    assert "2 workers trained models and scored sequences side by side, 1 thread(s) each" in (r2 / "results.md").read_text()
    assert "workers" not in (r1 / "results.md").read_text().split("## Main table")[0]
    assert key(res2["rows"]) == key(res1["rows"]) and len(res2["rows"]) > 2
    assert [r["method"] for r in res2["rows"]] == [r["method"] for r in res1["rows"]]  # same order too
    assert res2["coverage"] == res1["coverage"] and res2["coverage"]
    ped = res2["coverage"][0]  # every simulated test window has its carrying mode
    assert sum(m["windows"] for m in ped["per_mode"].values()) == ped["windows"]
    assert sum(m["windows"] * m["mean_error_m"] for m in ped["per_mode"].values()) == pytest.approx(
        ped["windows"] * ped["mean_error_m"])
    assert "## Displacement error per 1 s test window" in (r2 / "results.md").read_text()
    for label, m in res2["models"].items():
        a = read_checkpoint(r2 / m["checkpoint"])["state_dict"]
        b = read_checkpoint(r1 / res1["models"][label]["checkpoint"])["state_dict"]
        assert all(torch.equal(a[k], b[k]) for k in a), label


def test_onnx_inference_scores_like_torch(tiny_run, tmp_path):
    """[experiments] inference = "onnx" runs the EKF's networks through onnxruntime: same trained
    models (cached), every fused method scores within float tolerance of the torch run, and the
    batched network-only rungs (torch either way) are unchanged."""
    pytest.importorskip("onnxruntime", reason="the onnx extra is not installed")
    pytest.importorskip("onnx", reason="the onnx extra is not installed")
    import shutil

    from xionet_sim.eval.benchmark import run_suite

    out, first, _ = tiny_run
    run = tmp_path / "onnx"
    shutil.copytree(out / "cache", run / "cache")
    logs = []
    res = run_suite(tiny_suite(experiments=Experiments(ablations=["no_ekf"], max_test_sequences=1, inference="onnx")),
                    run, log=logs.append, progress=False)
    assert not any(m.startswith("[train]") and "cached" not in m for m in logs)
    torch_rows = {(r["method"], r["sequence"]): r for r in first["rows"]}
    for r in res["rows"]:
        ref = torch_rows[(r["method"], r["sequence"])]
        assert r["ate"] == pytest.approx(ref["ate"], rel=1e-4, abs=1e-5), r["method"]
        assert r.get("ekf", {}).get("accepted") == ref.get("ekf", {}).get("accepted"), r["method"]
    with pytest.raises(Exception, match="inference"):
        tiny_suite(experiments=Experiments(inference="tensorrt"))


def test_odometry_env_matches_harness(tiny_run):
    """Scoring a model through Odometry-v0 gives the harness's network-only numbers."""
    import xionet_sim.envs  # noqa: F401
    from xionet_sim.data.store import DatasetStore
    from xionet_sim.eval.benchmark import score
    from xionet_sim.eval.pipeline import predict_displacements, run_network_only
    from xionet_sim.train.checkpoint import load_checkpoint

    out, results, _ = tiny_run
    ckpt = out / results["models"]["expert/pedestrian"]["checkpoint"]
    model, _ = load_checkpoint(ckpt, "cpu")
    row = next(r for r in results["rows"] if r["method"] == "w/o EKF")
    store_dir = next(p for p in (out / "cache" / "data").iterdir() if (p / "manifest.json").is_file())
    seq = DatasetStore(store_dir).load(row["sequence"])
    env = gym.make("xionet_sim/Odometry-v0", sequences=[seq])
    obs, info = env.reset(seed=0)
    total, done = 0.0, False
    while not done:
        obs, reward, done, _, info = env.step(predict_displacements(obs[None], model)[0])
        total += reward
    assert total < 0
    # equal up to float32 kernels differing between batch sizes (the env feeds one window at a time)
    assert info["ate"] == pytest.approx(row["ate"], rel=1e-6)
    assert info["ate"] == pytest.approx(score(run_network_only(seq, model), 60.0)["ate"], rel=1e-6)


def test_odometry_env_passes_checker():
    from gymnasium.utils.env_checker import check_env
    from helpers import make_sequence

    from xionet_sim.envs.odometry import OdometryEnv

    env = OdometryEnv(sequences=[make_sequence(n=1600)])
    check_env(env, skip_render_check=True)
    obs, info = env.reset(seed=1)
    assert obs.shape == (6, 200) and info["attitude"] == "ground_truth"
    truth = env._truth[0]
    _, reward, _, _, info = env.step(truth)
    assert reward == pytest.approx(0.0, abs=1e-9)
    # a perfect displacement lands exactly on the ground truth at the window's end; in between,
    # the chained estimate is the chord of the curved path
    assert np.allclose(info["position_est"], info["position_gt"], atol=1e-9)
    assert 0 < info["ate"] < 0.05
