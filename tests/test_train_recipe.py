"""The short-run training recipe: input standardisation stored in the checkpoint, the warm-up +
cosine schedule, the covariance variance floor, best checkpoint by validation displacement
error, the TLIO variance detach relative to the epoch count, and the suite knobs for them."""

from __future__ import annotations

import math
from itertools import pairwise

import pytest
import torch
from test_train import _config as _train_config

from xionet_sim.data.dataset import Augment
from xionet_sim.errors import BenchmarkError, ConfigError
from xionet_sim.eval.suite import load_suite
from xionet_sim.models import registry
from xionet_sim.models.baselines.common import diagonal_output
from xionet_sim.models.normalize import VAR_FLOOR
from xionet_sim.models.xionet import covariance_outputs
from xionet_sim.train.checkpoint import FORMAT_VERSION, load_checkpoint, read_checkpoint, save_checkpoint
from xionet_sim.train.config import TrainConfig
from xionet_sim.train.trainer import _monitor_of, _Objective, train, warmup_cosine_factor

torch.set_num_threads(1)


def _config(store, **kw) -> TrainConfig:
    """test_train's tiny xionet run, shorter."""
    return _train_config(store, **{"epochs": 2, "max_windows_per_epoch": 32, **kw})


def test_input_norm_is_fitted_stored_and_applied_after_reload(training_store, tmp_path):
    result = train(_config(training_store, epochs=1), tmp_path / "run", progress=False)
    model, meta = load_checkpoint(result.checkpoint)
    assert meta["format"] == FORMAT_VERSION
    mean, std = model.input_norm.mean.squeeze(1), model.input_norm.std.squeeze(1)
    assert abs(float(mean[5]) - 9.81) < 0.05 and float(mean[:5].abs().max()) < 0.3  # accel z carries gravity
    assert float(std[5]) < 0.2  # the synthetic accel noise is 0.05 m/s^2
    x = torch.randn(4, 6, 200) * 0.05 + torch.tensor([0, 0, 0.2, 0, 0, 9.81]).view(1, 6, 1)
    with torch.no_grad():
        normalised = model(x)["disp"]
        model.input_norm.mean.zero_()
        model.input_norm.std.fill_(1.0)
        raw = model(x)["disp"]
    assert not torch.allclose(normalised, raw)  # the buffers are applied in forward
    off = train(_config(training_store, epochs=1, input_norm_windows=0), tmp_path / "off", progress=False)
    plain, _ = load_checkpoint(off.checkpoint)
    assert torch.equal(plain.input_norm.mean, torch.zeros(6, 1)) and torch.equal(plain.input_norm.std, torch.ones(6, 1))


def test_format_1_checkpoint_loads_with_identity_normalisation(tmp_path):
    torch.manual_seed(0)
    model = registry.build("xionet", "cpu")
    path = save_checkpoint(tmp_path / "old.pt", model, name="xionet", preset="cpu", overrides={}, kind="regressor")
    payload = read_checkpoint(path)
    payload["format"] = 1
    payload["state_dict"] = {k: v for k, v in payload["state_dict"].items() if not k.startswith("input_norm.")}
    torch.save(payload, path)
    old, meta = load_checkpoint(path)
    assert meta["format"] == 1 and torch.equal(old.input_norm.std, torch.ones(6, 1))
    x = torch.randn(2, 6, 200)
    with torch.no_grad():
        assert torch.equal(old(x)["disp"], model.eval()(x)["disp"])
    payload["format"] = 2  # a current checkpoint must hold its buffers
    torch.save(payload, path)
    with pytest.raises(Exception, match="input_norm"):
        load_checkpoint(path)


def test_warmup_cosine_shape_and_per_step_lr(training_store, tmp_path):
    f = [warmup_cosine_factor(s, 100, 10) for s in range(100)]
    assert f[0] == pytest.approx(1 / 11) and f[9] == pytest.approx(10 / 11) and f[10] == pytest.approx(1.0)
    assert all(a < b for a, b in pairwise(f[:11])) and all(a >= b for a, b in pairwise(f[10:]))
    assert f[55] == pytest.approx(0.5) and f[-1] < 1e-3
    # in training: lr per epoch start rises through the warm-up, then decays (steps, not epochs)
    result = train(_config(training_store, epochs=4, scheduler="warmup_cosine", warmup_fraction=0.3), tmp_path / "w",
                   progress=False)
    lrs = [r["lr"] for r in result.history]  # 2 steps/epoch, 8 steps, 2 warm-up steps
    assert lrs[0] == pytest.approx(1e-3 / 3) and lrs[1] == pytest.approx(1e-3)  # steps 0 and 2
    assert lrs[2] == pytest.approx(1e-3 * 0.5 * (1 + math.cos(math.pi * 2 / 6))) and lrs[2] > lrs[3]
    with pytest.raises(ConfigError, match="warmup_fraction"):
        _config(training_store, warmup_fraction=1.0)


def test_covariance_heads_have_a_variance_floor():
    raw = torch.full((2, 9), -50.0)  # a head asking for variances of e^-50 m^2 (or sigma ~ 0)
    raw[:, 6:] = 0.0  # the full covariance's off-diagonal Cholesky entries
    for out in (covariance_outputs(raw, "diag"), covariance_outputs(raw, "full"),
                diagonal_output(raw[:, :3], raw[:, 3:6])):  # TLIO's and CTIN's output
        var = torch.diagonal(out["cov"], dim1=-2, dim2=-1)
        assert float(var.min()) >= VAR_FLOOR * (1 - 1e-5) and float(var.max()) < 1.02 * VAR_FLOOR
        if "log_var" in out:  # the loss sees the floored variance too
            assert torch.allclose(out["log_var"].exp(), var)
    big = covariance_outputs(torch.full((2, 9), 2.0), "diag")["log_var"]
    assert torch.allclose(big, torch.full_like(big, 2.0), atol=1e-3)  # far above the floor: unchanged


def test_best_checkpoint_is_chosen_by_val_disp_error(training_store, tmp_path):
    for monitor, column in (("auto", "val_disp_error_m"), ("val_loss", "val_loss")):
        result = train(_config(training_store, epochs=4, lr=3e-3, monitor=monitor), tmp_path / monitor, progress=False)
        values = [r[column] for r in result.history]
        best = read_checkpoint(result.checkpoint)["epoch"]
        assert result.monitor == column and best == values.index(min(values)) and result.best_score == min(values)
    assert _monitor_of(_config(training_store), "regressor", True) == "val_disp_error_m"
    assert _monitor_of(_config(training_store), "classifier", True) == "val_loss"
    assert _monitor_of(_config(training_store), "regressor", False) == "train_loss"
    with pytest.raises(ConfigError, match="monitor"):
        _monitor_of(_config(training_store, monitor="val_disp_error_m"), "classifier", True)
    with pytest.raises(ConfigError, match="monitor"):
        _config(training_store, monitor="ate")


def test_tlio_variance_detach_is_relative_to_the_epochs(training_store, tmp_path):
    result = train(_config(training_store, model="tlio", loss="tlio_nll", epochs=3, tlio_detach_fraction=0.5), tmp_path / "t",
                   progress=False)
    assert len(result.history) == 3
    detach = round(0.5 * 3)  # what the trainer passes on: epochs 0 and 1 detached
    obj = _Objective("regressor", "tlio_nll", {}, detach)
    for epoch, frozen in ((0, True), (1, True), (2, False)):
        log_var = torch.zeros(4, 3, requires_grad=True)
        obj({"disp": torch.zeros(4, 3, requires_grad=True), "log_var": log_var}, {"y": torch.full((4, 3), 2.0)}, epoch).backward()
        assert (log_var.grad is None or not log_var.grad.abs().sum()) == frozen, epoch
    with pytest.raises(ConfigError, match="tlio_detach_fraction"):
        _config(training_store, tlio_detach_fraction=1.5)


def test_best_checkpoint_never_comes_from_an_epoch_with_the_variance_detached(training_store, tmp_path):
    """A detached epoch's covariance head is as initialised (sigma = 1 m on every window): in the
    quick suite TLIO's best validation displacement error fell in such an epoch, and the EKF then
    fused a constant 1 m sigma. The learning rate here makes the early epochs the better ones."""
    result = train(_config(training_store, model="tlio", loss="tlio_nll", epochs=4, tlio_detach_fraction=0.5,
                           lr=3e-3, scheduler="cosine"), tmp_path / "t", progress=False)
    values = [r["val_disp_error_m"] for r in result.history]
    best = read_checkpoint(result.checkpoint)["epoch"]
    assert best >= 2 and result.best_score == min(values[2:])
    assert _Objective("regressor", "tlio_nll", {}, 10).first_candidate_epoch(10) == 9  # all detached: the last
    assert _Objective("regressor", "huber_gaussian", {}, 5).first_candidate_epoch(10) == 0


def _suite_refuses(tmp_path, lines: str, match: str) -> None:
    """A minimal suite (one Go2 set, an X-IONet expert) plus ``lines`` after its [expert] table
    is refused at load time with an error that names ``match``."""
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[[sim]]\nname = "a"\nplatform = "go2"\n[expert]\nmodel = "xionet"\n' + lines + "\n")
    with pytest.raises(BenchmarkError, match=match):
        load_suite(str(bad))


def test_suite_training_exposes_augmentation_and_schedule(tmp_path):
    quick = load_suite("quick").training
    cfg = TrainConfig(**quick.train_kwargs())
    assert cfg.augment.gravity_tilt_deg == quick.gravity_tilt_deg and cfg.scheduler == quick.scheduler
    assert TrainConfig(**quick.train_kwargs("classifier")).augment == Augment()
    assert cfg.tlio_detach_fraction == quick.tlio_detach_fraction == 0.75  # short budgets fit the mean longer
    # the random yaw on every platform's windows (robots trained without it lose in ATE: the
    # docstring of data.dataset.Augment), and a suite can name the platforms that get it
    assert cfg.augment.yaw_for("pedestrian") and cfg.augment.yaw_for("quadruped")
    only = tmp_path / "only.toml"
    only.write_text('name = "x"\n[[sim]]\nname = "a"\nplatform = "go2"\n[expert]\nmodel = "xionet"\n'
                    '[training]\nrandom_yaw_platforms = ["pedestrian"]\n')
    aug = TrainConfig(**load_suite(str(only)).training.train_kwargs()).augment
    assert aug.yaw_for("pedestrian") and not aug.yaw_for("quadruped")
    for line, field in (("gravity_tilt_deg = -1.0", "gravity_tilt_deg"), ("tlio_detach_fraction = 1.5", "tlio_detach_fraction"),
                        ('scheduler = "linear"', "scheduler"), ('random_yaw_platforms = ["pedestrians"]', "random_yaw_platforms")):
        _suite_refuses(tmp_path, "[training]\n" + line, field)


def test_loss_params_reach_the_loss_and_unknown_ones_are_refused(training_store, tmp_path):
    """The quick suite's expert trains with a quadratic Huber zone (delta 1 m): the paper's 5 mm
    acts as L1 on every error these networks make. A misspelt parameter must not be swallowed
    by the loss's ``**_``."""
    from xionet_sim.models import losses

    assert losses.loss_parameters("huber_gaussian") == ("delta", "lam") and losses.loss_parameters("mse") == ()
    obj = _Objective("regressor", "huber_gaussian", {"delta": 1.0}, 0)
    pred = {"disp": torch.zeros(2, 3), "log_var": torch.zeros(2, 3)}
    batch = {"y": torch.full((2, 3), 0.2)}
    assert float(obj(pred, batch, 0)) == pytest.approx(0.5 * 0.2**2 + 1e-4 * 0.2**2, rel=1e-6)
    assert float(_Objective("regressor", "huber_gaussian", {}, 0)(pred, batch, 0)) == pytest.approx(
        0.005 * (0.2 - 0.0025) + 1e-4 * 0.2**2, rel=1e-6)
    with pytest.raises(ConfigError, match="loss_params"):
        train(_config(training_store, loss="huber_gaussian", loss_params={"detla": 1.0}), tmp_path / "bad", progress=False)
    with pytest.raises(ConfigError, match="loss_params"):
        train(_config(training_store, loss="mse", loss_params={"delta": 1.0}), tmp_path / "bad2", progress=False)
    quick = load_suite("quick")
    assert quick.expert.loss == "huber_gaussian" and quick.expert.loss_params == {"delta": 1.0}
    _suite_refuses(tmp_path, "loss_params = { detla = 1.0 }", "detla")
    _suite_refuses(tmp_path, "loss_params = { delta = -1.0 }", "loss_params.delta")
