"""The online odometer (eval/online.py), its filter (filter.runner.OnlineFilter), the ONNX
export and the ``run`` / ``export`` commands, on tiny untrained models saved as a benchmark run
and as a ``train`` run."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers_windows import tumbling_sequence

from xionet_sim.cli import main
from xionet_sim.errors import FilterError, ModelError
from xionet_sim.eval import online
from xionet_sim.eval.pipeline import ModelSource, RoutedSource, ekf_config_for, ekf_setup, run_ekf
from xionet_sim.filter.ekf import CloningEkf
from xionet_sim.filter.runner import GroundTruthSource, InitialState, OnlineFilter, run_filter
from xionet_sim.models import registry
from xionet_sim.train.checkpoint import save_checkpoint

PLATFORMS = ["pedestrian", "quadruped"]
TINY = {"d_model": 8, "d_ff": 16, "n_heads": 2, "e_layers": 1, "router_factor": 2}


def _save(d: Path, name: str, preset: str, overrides: dict, kind: str, seed: int) -> None:
    torch.manual_seed(seed)
    model = registry.build(name, preset, **overrides)
    # a fitted input standardisation (gravity on accel z), so that every path below must apply it
    model.input_norm.fit(torch.randn(8, 6, 200) * torch.linspace(0.5, 2.0, 6).view(1, 6, 1)
                         + torch.tensor([0.0, 0.0, 0.1, 0.0, 0.0, 9.81]).view(1, 6, 1))
    d.mkdir(parents=True, exist_ok=True)
    save_checkpoint(d / "best.pt", model, name=name, preset=preset, overrides=overrides, kind=kind,
                    platforms=PLATFORMS if kind == "classifier" else PLATFORMS[:1])


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """A benchmark run's layout (results.json naming cache/train/<key>/best.pt, done.json beside
    it; the quadruped expert with a full covariance) and a train run (best.pt)."""
    root = tmp_path_factory.mktemp("runs")
    bench = root / "bench"
    specs = [("classifier", "classifier", "cpu", {}, "classifier"),
             ("expert/pedestrian", "xionet", "cpu", TINY, "regressor"),
             ("expert/quadruped", "xionet", "cpu_full", TINY, "regressor")]
    models = {}
    for seed, (label, name, preset, ov, kind) in enumerate(specs):
        d = bench / "cache" / "train" / f"key{seed}"
        _save(d, name, preset, ov, kind, seed)
        (d / "done.json").write_text(json.dumps({"label": label, "checkpoint": "best.pt", "fixed_cov": None}))
        models[label] = {"checkpoint": str((d / "best.pt").relative_to(bench))}
    (bench / "results.json").write_text(json.dumps({"platforms": PLATFORMS, "models": models}))
    train = root / "train"
    _save(train, "xionet", "cpu", TINY, "regressor", 7)
    return {"bench": bench, "train": train, "root": root}


@pytest.fixture(scope="module")
def seq():
    return tumbling_sequence(n=805, seed=3)  # not a whole number of blocks: a partial last one


@pytest.fixture(scope="module")
def routed_offline(runs, seq):
    """The offline pipeline (run_ekf + RoutedSource) on ``seq``: (source, FilterResult)."""
    run = online.load_run(runs["bench"])
    src = RoutedSource(run.classifier, run.experts, run.platforms)
    return src, run_ekf(seq, src, ekf_config_for(seq))[1]


@pytest.fixture(scope="module")
def onnx_dir(runs):
    if not HAVE_ONNX:
        pytest.skip("onnx and onnxruntime are not installed (pip install 'xionet-sim[onnx]')")
    out = runs["root"] / "onnx"
    assert main(["export", "--model", str(runs["bench"]), "--out", str(out)]) == 0
    return out


def _assert_same_result(a, b):
    for name in ("p", "v", "R", "b_g", "b_a", "sigma_p", "sigma_theta"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_array_equal(a.updates.displacement, b.updates.displacement)
    np.testing.assert_array_equal(a.updates.status, b.updates.status)
    assert a.stats == b.stats


def test_routed_odometer_is_the_offline_pipeline_to_the_bit(runs, seq, routed_offline):
    run = online.load_run(runs["bench"])
    assert run.platforms == PLATFORMS and run.classifier is not None
    config = ekf_config_for(seq)
    src, offline = routed_offline
    assert offline.stats.accepted > 20 and np.isfinite(offline.p).all()

    setup = ekf_setup(seq, config)
    odo = online.Odometer.from_run(runs["bench"], config=setup.config, init=setup.init)
    estimates = odo.push_many(setup.part.t, setup.part.gyro, setup.part.accel)
    result = odo.finish()
    _assert_same_result(result, offline)
    assert odo.decisions == src.decisions
    # one estimate per completed block, each the state the offline run holds at that sample
    assert len(estimates) == (len(seq.t) - 1) // 10
    for e in estimates[::13] + [estimates[-1]]:
        np.testing.assert_array_equal(e.p, offline.p[e.index])
        np.testing.assert_array_equal(e.v, offline.v[e.index])
        assert e.P.shape == (15, 15) and np.allclose(np.sqrt(np.diag(e.P)[6:9]), offline.sigma_p[e.index])
    assert {e.update for e in estimates} >= {"accepted", ""}


def test_train_run_odometer_matches_model_source(runs, seq):
    run = online.load_run(runs["train"])
    (only,) = run.experts.values()
    config = ekf_config_for(seq)
    _, offline = run_ekf(seq, ModelSource(only), config)
    setup = ekf_setup(seq, config)
    odo = online.Odometer.from_run(runs["train"], config=setup.config)
    odo.start(setup.init)
    for k in range(0, len(setup.part.t), 37):  # arrivals in uneven chunks
        odo.push_many(setup.part.t[k:k + 37], setup.part.gyro[k:k + 37], setup.part.accel[k:k + 37])
    _assert_same_result(odo.finish(), offline)
    assert odo.decisions == []


@pytest.mark.parametrize("kernels", [True, False], ids=["kernels", "numpy"])
def test_online_filter_equals_run_filter(monkeypatch, seq, kernels):
    if not kernels:
        monkeypatch.setattr(CloningEkf, "use_kernels", False)
    init = InitialState.from_ground_truth(seq.t, seq.gt_p, seq.gt_q, index=3)
    offline = run_filter(seq.t, seq.gyro, seq.accel, GroundTruthSource(seq.gt_p, q=seq.gt_q), None, init)
    f = OnlineFilter(GroundTruthSource(seq.gt_p, q=seq.gt_q), None, init, capacity=64)  # grows on the way
    for k in range(len(seq.t)):
        f.push(seq.t[k], seq.gyro[k], seq.accel[k])
    _assert_same_result(f.finish(), offline)


def test_static_start_waits_for_a_second(runs, seq):
    odo = online.Odometer.from_run(runs["train"], config=ekf_config_for(seq))
    assert odo.push_many(seq.t[:199], seq.gyro[:199], seq.accel[:199]) == []
    assert len(odo.push(seq.t[199], seq.gyro[199], seq.accel[199])) == 19
    odo.push_many(seq.t[200:], seq.gyro[200:], seq.accel[200:])
    init = InitialState.static_start(seq.accel, seq.gyro)
    (only,) = online.load_run(runs["train"]).experts.values()
    offline = run_filter(seq.t, seq.gyro, seq.accel, ModelSource(only), ekf_config_for(seq), init)
    _assert_same_result(odo.finish(), offline)


def test_bad_samples_and_layouts_are_named(runs, tmp_path, seq):
    init = InitialState.from_ground_truth(seq.t, seq.gt_p, seq.gt_q)
    f = OnlineFilter(None, None, init)
    f.push(0.0, seq.gyro[0], seq.accel[0])
    with pytest.raises(FilterError, match="field 't'"):
        f.push(0.0, seq.gyro[1], seq.accel[1])
    with pytest.raises(FilterError, match="NaN"):
        f.push(0.01, [np.nan, 0, 0], seq.accel[1])
    g = seq.gyro[1:30].copy()
    g[12, 1] = np.inf
    with pytest.raises(FilterError, match="sample 13"):
        f.push_many(seq.t[1:30], g, seq.accel[1:30])
    assert f.n == 13  # the good samples before it are kept
    with pytest.raises(ModelError, match="neither a benchmark run"):
        online.load_run(tmp_path)
    with pytest.raises(ModelError, match="backend"):
        online.Odometer.from_run(runs["train"], backend="tf")


HAVE_ONNX = all(importlib.util.find_spec(m) is not None for m in ("onnx", "onnxruntime"))
onnx_needed = pytest.mark.skipif(not HAVE_ONNX, reason="onnx and onnxruntime are not installed "
                                                       "(pip install 'xionet-sim[onnx]')")


@onnx_needed
def test_onnx_export_equals_torch_on_windows(runs, seq, onnx_dir):
    import onnxruntime as ort

    from xionet_sim.data.windows import network_frame
    from xionet_sim.frames import quat_to_rotmat

    out = onnx_dir
    manifest = json.loads((out / online.MANIFEST).read_text())
    assert manifest["platforms"] == PLATFORMS and manifest["classifier"] == "classifier.onnx"
    R = quat_to_rotmat(seq.gt_q)
    X = np.stack([network_frame(seq.gyro[i:i + 200], seq.accel[i:i + 200], R[i:i + 200])[0]
                  for i in range(0, 600, 75)]).astype(np.float32)
    run = online.load_run(runs["bench"])
    assert float(run.experts["pedestrian"].input_norm.mean[5]) > 9.0  # the export must carry the normalisation
    with torch.no_grad():
        logits = run.classifier(torch.from_numpy(X)).numpy()
        ref = {p: run.experts[p](torch.from_numpy(X)) for p in PLATFORMS}
    sess = ort.InferenceSession(str(out / "classifier.onnx"), providers=["CPUExecutionProvider"])
    np.testing.assert_allclose(sess.run(None, {"x": X})[0], logits, atol=1e-5, rtol=0)
    for p in PLATFORMS:
        sess = ort.InferenceSession(str(out / manifest["experts"][p]), providers=["CPUExecutionProvider"])
        disp, cov = sess.run(None, {"x": X})
        np.testing.assert_allclose(disp, ref[p]["disp"].numpy(), atol=1e-5, rtol=0)
        np.testing.assert_allclose(cov, ref[p]["cov"].numpy(), atol=1e-5, rtol=0)
        assert np.abs(cov - np.swapaxes(cov, 1, 2)).max() < 1e-7 and (np.linalg.eigvalsh(cov) > 0).all()


@onnx_needed
def test_cli_run_writes_tum_that_evo_reads(runs, seq, tmp_path, routed_offline, onnx_dir):
    from evo.tools.file_interface import read_tum_trajectory_file

    from xionet_sim.data.store import write_sequence

    path = tmp_path / "seq.h5"
    write_sequence(path, seq)
    offline = routed_offline[1]
    cases = [(runs["bench"], "torch", 1e-8),  # the offline trajectory, up to the file's 9 decimals
             (onnx_dir, "onnx", 1e-4),  # the exported files (dynamic batch)
             (runs["bench"], "onnx", 1e-4)]  # exported in memory at batch 1
    for k, (model, backend, tol) in enumerate(cases):
        tum = tmp_path / f"{k}.txt"
        auto = [] if k == 1 else ["--backend", backend]  # an export picks onnx by itself
        assert main(["run", "--model", str(model), "--input", str(path), "--out", str(tum), *auto]) == 0
        traj = read_tum_trajectory_file(str(tum))
        assert traj.num_poses == len(offline.t)
        np.testing.assert_allclose(traj.timestamps, offline.t, atol=1e-9)
        np.testing.assert_allclose(traj.positions_xyz, offline.p, atol=tol, rtol=0)
        q = offline.q * np.sign(offline.q[:, :1])  # TUM is scalar-last; evo gives w, x, y, z back
        q_evo = traj.orientations_quat_wxyz * np.sign(traj.orientations_quat_wxyz[:, :1])
        np.testing.assert_allclose(q_evo, q, atol=max(tol, 1e-8), rtol=0)


def test_cli_run_at_another_update_rate_is_the_offline_pipeline_at_that_rate(runs, seq, tmp_path, capsys):
    """``run --update-hz 5``: the offline pipeline with ``update_every`` 40 (a quarter of the
    default's updates); a rate that is not a whole number of clone steps is refused, exit 2."""
    import dataclasses

    from evo.tools.file_interface import read_tum_trajectory_file

    from xionet_sim.data.store import write_sequence

    path = tmp_path / "seq.h5"
    write_sequence(path, seq)
    run = online.load_run(runs["bench"])
    src = RoutedSource(run.classifier, run.experts, run.platforms)
    ref = run_ekf(seq, src, dataclasses.replace(ekf_config_for(seq), update_every=40))[1]
    default = run_ekf(seq, RoutedSource(run.classifier, run.experts, run.platforms), ekf_config_for(seq))[1]
    assert 3 * len(ref.updates.i) < len(default.updates.i)
    tum = tmp_path / "5hz.txt"
    assert main(["run", "--model", str(runs["bench"]), "--input", str(path), "--out", str(tum), "--backend", "torch",
                 "--update-hz", "5"]) == 0
    assert f"{len(ref.updates.i)} updates" in capsys.readouterr().out
    np.testing.assert_allclose(read_tum_trajectory_file(str(tum)).positions_xyz, ref.p, atol=1e-8, rtol=0)
    assert main(["run", "--model", str(runs["bench"]), "--input", str(path), "--out", str(tmp_path / "x.txt"),
                 "--update-hz", "3"]) == 2
    err = capsys.readouterr().err
    assert "--update-hz" in err and "3 Hz" in err and not (tmp_path / "x.txt").exists()


def test_cli_errors_are_one_line(runs, tmp_path, capsys):
    assert main(["run", "--model", str(tmp_path), "--input", str(tmp_path / "nope.h5"),
                 "--out", str(tmp_path / "t.txt")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "nope.h5" in err
    assert main(["export", "--model", str(tmp_path), "--out", str(tmp_path / "x")]) == 2
    assert "neither a benchmark run" in capsys.readouterr().err


@pytest.mark.parametrize("backend", ["torch", "onnx"])
def test_sequences_in_lockstep_share_network_batches_and_keep_their_results(runs, backend):
    """run_ekf_many: each sequence's trajectory is its own run_ekf's (up to the networks' float
    rounding at another batch size), its decisions its own, while the windows of the sequences
    go through the networks together."""
    from xionet_sim.eval.pipeline import run_ekf_many

    if backend == "onnx" and not HAVE_ONNX:
        pytest.skip("onnx and onnxruntime are not installed (pip install 'xionet-sim[onnx]')")
    seqs = [tumbling_sequence(n=n, seed=s) for n, s in ((805, 3), (1210, 4), (630, 5))]
    run = online.load_run(runs["bench"])
    models = online.TorchModels(run) if backend == "torch" else online.OnnxModels.from_run(run)
    alone = []
    for s in seqs:
        src = online.RoutedModels(models, run.platforms, run.fixed_covs)
        alone.append((src, run_ekf(s, src, ekf_config_for(s))[1]))
    sizes = []
    expert_many = models.expert_many
    models.expert_many = lambda k, X: sizes.append(len(X)) or expert_many(k, X)
    sources = [online.RoutedModels(models, run.platforms, run.fixed_covs) for _ in seqs]
    together = run_ekf_many(seqs, sources, [ekf_config_for(s) for s in seqs])
    assert max(sizes) == 3 and sum(sizes) == sum(len(src.decisions) for src, _ in alone)
    for (src, ref), (traj, res), mine in zip(alone, together, sources):
        assert res.stats.accepted == ref.stats.accepted > 10
        np.testing.assert_allclose(res.p, ref.p, atol=1e-5, rtol=0)
        np.testing.assert_array_equal(res.updates.status, ref.updates.status)
        np.testing.assert_array_equal(traj.p_est, res.p)
        assert [(i, k) for i, k, _ in mine.decisions] == [(i, k) for i, k, _ in src.decisions]
        np.testing.assert_allclose([c for *_, c in mine.decisions], [c for *_, c in src.decisions], atol=1e-6)
    # sources without a shared batch measure one window at a time: run_ekf's results to the bit
    plain = run_ekf_many(seqs[:2], [RoutedSource(run.classifier, run.experts, run.platforms) for _ in range(2)],
                         [ekf_config_for(s) for s in seqs[:2]])
    for (_, ref), (_, res) in zip(alone, plain):
        if backend == "torch":
            _assert_same_result(res, ref)


def test_cli_run_all_scores_a_store_in_lockstep_and_reports_what_it_skips(runs, seq, tmp_path, routed_offline,
                                                                           capsys):
    """``run --all``: one TUM file per sequence, each the single-sequence trajectory (within the
    batch's float rounding); a sequence without ground truth starts still; one that cannot
    start is named and skipped, the others still written, exit 1."""
    from evo.tools.file_interface import read_tum_trajectory_file

    from xionet_sim.data.store import DatasetStore

    store = DatasetStore(tmp_path / "store", create=True)
    store.add(seq.replace(name="first"), "test")
    store.add(tumbling_sequence(n=1010, seed=8, name="walk 2"), "test")
    nogt = tumbling_sequence(n=700, seed=9, name="no_gt")
    store.add(nogt.replace(gt_p=None, gt_q=None), "test")
    out = tmp_path / "tum"
    assert main(["run", "--model", str(runs["bench"]), "--input", str(store.root), "--all", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "3 sequence(s)" in printed and "x real time" in printed and "start static" in printed
    assert sorted(p.name for p in out.iterdir()) == ["first.txt", "no_gt.txt", "walk_2.txt"]
    traj = read_tum_trajectory_file(str(out / "first.txt"))
    offline = routed_offline[1]
    np.testing.assert_allclose(traj.timestamps, offline.t, atol=1e-9)
    np.testing.assert_allclose(traj.positions_xyz, offline.p, atol=1e-5, rtol=0)
    store.add(tumbling_sequence(n=150, seed=10, name="short").replace(gt_p=None, gt_q=None), "test")
    assert main(["run", "--model", str(runs["bench"]), "--input", str(store.root), "--all",
                 "--out", str(tmp_path / "tum2")]) == 1
    printed = capsys.readouterr().out
    assert "skipped short:" in printed and "too short for a static start" in printed
    assert len(list((tmp_path / "tum2").iterdir())) == 3
    assert main(["run", "--model", str(runs["bench"]), "--input", str(store.root), "--all", "--sequence", "first",
                 "--out", str(tmp_path / "x")]) == 2


def test_cli_run_all_writes_a_diverged_sequence_up_to_its_divergence(runs, seq, tmp_path, monkeypatch, capsys):
    """A filter that diverges on one sequence of ``run --all`` (here: a speed bound no walk
    keeps) is reported with the time it failed, its TUM file holds the poses before it, and the
    other sequences are written as usual: a void estimate must not abort the run."""
    import dataclasses

    from evo.tools.file_interface import read_tum_trajectory_file

    from xionet_sim.commands import online as online_cmd
    from xionet_sim.data.store import DatasetStore

    store = DatasetStore(tmp_path / "store", create=True)
    store.add(seq.replace(name="fine"), "test")
    store.add(seq.replace(name="diverges"), "test")
    config = online_cmd._config
    monkeypatch.setattr(online_cmd, "_config", lambda s, hz: dataclasses.replace(
        config(s, hz), max_speed=1e-3) if s.name == "diverges" else config(s, hz))
    out = tmp_path / "tum"
    assert main(["run", "--model", str(runs["bench"]), "--input", str(store.root), "--all", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "diverges:" in printed and "diverged at" in printed and "2 sequence(s)" in printed
    fine, bad = (read_tum_trajectory_file(str(out / f"{n}.txt")) for n in ("fine", "diverges"))
    assert len(fine.timestamps) > len(bad.timestamps) and np.isfinite(bad.positions_xyz).all()


def test_run_filters_without_a_batch_answer_is_run_filter_to_the_bit(seq):
    """With no ``measure_many`` each stream's own source answers, frame-using sources included
    (``uses_frame``: they get ``R_yaw``): every result is its run_filter's, bit for bit."""
    from xionet_sim.filter.runner import FilterJob, run_filters

    init = InitialState.from_ground_truth(seq.t, seq.gt_p, seq.gt_q)

    def sources():
        return [GroundTruthSource(seq.gt_p, noise_sigma=0.01, seed=1, q=seq.gt_q, frame=f) for f in ("true", "filter")]

    alone = [run_filter(seq.t, seq.gyro, seq.accel, s, None, init) for s in sources()]
    together = run_filters([FilterJob(seq.t, seq.gyro, seq.accel, s, None, init) for s in sources()])
    for a, b in zip(alone, together, strict=True):
        _assert_same_result(b, a)


def test_every_source_holds_the_platform_through_quiet_windows(runs):
    """RoutedSource, RoutedModels one by one and RoutedModels in a batch route a window with no
    gait to the majority platform of the recent moving windows (models.classifier.RoutingMemory),
    and agree with each other on every decision."""
    import dataclasses

    from xionet_sim.models.classifier import quiet_windows

    class QuietIsQuadruped(torch.nn.Module):
        """Logits for 'pedestrian' on moving windows and 'quadruped' on still ones."""

        def forward(self, x):
            still = (x[:, 3:].std(dim=2).norm(dim=1) < 0.3).float()
            return torch.stack([1.0 - still, still], dim=1) * 4.0

    run = dataclasses.replace(online.load_run(runs["bench"]), classifier=QuietIsQuadruped())
    rng = np.random.default_rng(0)
    moving = [(rng.normal(0, 2.0, (6, 200)) + np.array([0, 0, 0, 0, 0, 9.81])[:, None]).astype(np.float32)
              for _ in range(12)]
    quiet = [(rng.normal(0, 0.02, (6, 200)) + np.array([0, 0, 0, 0.3, 0, 9.81])[:, None]).astype(np.float32)
             for _ in range(4)]
    assert not quiet_windows(np.stack(moving)).any() and quiet_windows(np.stack(quiet)).all()
    xs = moving + quiet
    one = RoutedSource(run.classifier, run.experts, run.platforms)
    two = online.RoutedModels(online.TorchModels(run), run.platforms, run.fixed_covs)
    many = online.RoutedModels(two.models, run.platforms, run.fixed_covs)
    for n, x in enumerate(xs):
        one.measure(x, n, n + 200)
        two.measure(x, n, n + 200)
    many.measure_many([(many, x, n) for n, x in enumerate(xs)])
    ks = [k for _, k, _ in one.decisions]
    assert ks == [k for _, k, _ in two.decisions] == [k for _, k, _ in many.decisions]
    assert ks[:len(moving)] == [0] * len(moving)  # the classifier's own choice
    assert ks[len(moving):] == [0] * len(quiet)  # held: the classifier alone said 1 there
