"""Trainer: exact resume, determinism, checkpoints, early stopping, the CLI, DDP."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from xionet_sim.cli import main as cli_main
from xionet_sim.data.dataset import Augment, WindowDataset
from xionet_sim.data.windows import WindowSpec
from xionet_sim.errors import ConfigError, TrainingError
from xionet_sim.models import registry
from xionet_sim.train.checkpoint import load_checkpoint, read_checkpoint
from xionet_sim.train.config import TrainConfig, load_train_config
from xionet_sim.train.trainer import EpochSampler, train

torch.set_num_threads(1)
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def store(training_store):
    return training_store


def _config(store, **kw) -> TrainConfig:
    base = {"model": "xionet", "preset": "cpu", "data": (str(store.root),), "epochs": 3, "batch_size": 16,
            "max_windows_per_epoch": 48, "val_stride": 50, "lr": 1e-3, "seed": 3, "augment": Augment(random_yaw=True)}
    return TrainConfig(**{**base, **kw})


class KilledAt(Exception):
    pass


class Killing(torch.utils.data.Dataset):
    """Forwards to a dataset, and dies part-way into epoch ``at_epoch`` (a simulated kill)."""

    def __init__(self, ds, at_epoch: int, after_items: int = 20):
        self.ds, self.at_epoch, self.after_items, self.seen = ds, at_epoch, after_items, 0
        self.platforms = ds.platforms

    def set_epoch(self, e):
        self.ds.set_epoch(e)
        self.epoch = e

    def __len__(self):
        return len(self.ds)

    def __getitem__(self, i):
        if self.epoch == self.at_epoch:
            self.seen += 1
            if self.seen > self.after_items:
                raise KilledAt()
        return self.ds[i]


def _datasets(store, cfg):
    spec = WindowSpec(stride=cfg.window_stride)
    tr = WindowDataset(store, "train", spec=spec, augment=cfg.augment, seed=cfg.seed)
    va = WindowDataset(store, "val", spec=WindowSpec(stride=cfg.val_stride))
    return tr, va


def test_resumed_run_equals_uninterrupted_run(store, tmp_path):
    cfg = _config(store)
    full = train(cfg, tmp_path / "full", progress=False, datasets=_datasets(store, cfg))
    tr, va = _datasets(store, cfg)
    with pytest.raises(KilledAt):
        train(cfg, tmp_path / "resumed", progress=False, datasets=(Killing(tr, at_epoch=2), va))
    assert len(json.loads((tmp_path / "resumed" / "history.json").read_text())) == 2  # epochs 0, 1 done
    again = train(cfg, tmp_path / "resumed", resume=True, progress=False, datasets=_datasets(store, cfg))
    a = read_checkpoint(full.last_checkpoint)["state_dict"]
    b = read_checkpoint(again.last_checkpoint)["state_dict"]
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k
    assert [r["train_loss"] for r in full.history] == [r["train_loss"] for r in again.history]
    assert full.best_score == again.best_score
    # and the run actually trained: the weights moved and differ from another seed's run
    other = train(_config(store, seed=4), tmp_path / "other", progress=False, datasets=_datasets(store, cfg))
    c = read_checkpoint(other.last_checkpoint)["state_dict"]
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_checkpoint_round_trip_and_provenance(store, tmp_path):
    cfg = _config(store, epochs=1, preset="cpu_full")
    result = train(cfg, tmp_path / "run", progress=False)
    model, meta = load_checkpoint(result.checkpoint)
    assert meta["model"] == "xionet" and meta["preset"] == "cpu_full" and meta["config"]["seed"] == 3
    prov = meta["provenance"]
    assert prov["stores"][0]["path"] == str(store.root.resolve()) and len(prov["stores"][0]["manifest_sha256"]) == 64
    assert prov["splits"] == {"train": ["tr0", "tr1"], "val": ["va0"]}
    row = meta["history"][0]
    assert {"train_loss", "val_loss", "lr", "time_s", "val_disp_error_m", "val_coverage_3sigma"} <= set(row)
    assert 0.0 <= row["val_coverage_3sigma"] <= 1.0
    csv_lines = (tmp_path / "run" / "history.csv").read_text().splitlines()
    assert csv_lines[0].startswith("epoch,train_loss,val_loss") and len(csv_lines) == 2
    # the rebuilt model reproduces the saved one
    again, _ = load_checkpoint(result.checkpoint)
    x = torch.randn(3, 6, 200)
    with torch.no_grad():
        assert torch.equal(model(x)["chol"], again(x)["chol"])
    assert not list((tmp_path / "run").glob("*.tmp"))


def test_existing_run_is_not_overwritten_and_resume_checks_config(store, tmp_path):
    cfg = _config(store, epochs=1)
    train(cfg, tmp_path / "run", progress=False)
    with pytest.raises(TrainingError, match="--resume"):
        train(cfg, tmp_path / "run", progress=False)
    with pytest.raises(TrainingError, match="lr"):
        train(_config(store, epochs=2, lr=5e-4), tmp_path / "run", resume=True, progress=False)
    # extending the epoch budget is allowed
    longer = train(_config(store, epochs=2), tmp_path / "run", resume=True, progress=False)
    assert [r["epoch"] for r in longer.history] == [0, 1]


def test_early_stopping_and_schedules(store, tmp_path):
    # an lr too small to change float32 weights: the validation loss never improves after epoch 0
    cfg = _config(store, epochs=6, patience=2, lr=1e-15, augment=Augment())
    result = train(cfg, tmp_path / "stop", progress=False)
    assert result.stopped_early and len(result.history) == 3
    cos = train(_config(store, epochs=2, scheduler="cosine", loss="tlio_nll", grad_clip=0.1),
                tmp_path / "cos", progress=False)
    assert cos.history[1]["lr"] < cos.history[0]["lr"]


def test_fine_tuning_starts_from_the_checkpoint_and_refuses_another_model(store, tmp_path):
    parent = train(_config(store, epochs=1), tmp_path / "parent", progress=False)
    start = read_checkpoint(parent.checkpoint)["state_dict"]
    # an lr too small to change float32 weights: the fine-tuned run ends where it started, which
    # must be the parent's weights (input standardisation included), not a fresh initialisation
    tuned = train(_config(store, epochs=1, lr=1e-15, init_from=str(parent.checkpoint)), tmp_path / "tuned",
                  progress=False)
    ck = read_checkpoint(tuned.last_checkpoint)
    assert all(torch.equal(start[k], ck["state_dict"][k]) for k in start)
    assert ck["provenance"]["init_from"]["path"] == str(parent.checkpoint.resolve())
    assert len(ck["provenance"]["init_from"]["sha256"]) == 64
    fresh = read_checkpoint(train(_config(store, epochs=1, lr=1e-15), tmp_path / "fresh", progress=False)
                            .last_checkpoint)["state_dict"]
    assert not all(torch.equal(start[k], fresh[k]) for k in start)
    # another preset, or a file that is not a checkpoint: a config error naming the field
    with pytest.raises(ConfigError, match="init_from.*cpu_full"):
        train(_config(store, preset="cpu_full", init_from=str(parent.checkpoint)), tmp_path / "other", progress=False)
    junk = tmp_path / "junk.pt"
    junk.write_text("not a checkpoint")
    with pytest.raises(ConfigError, match="init_from.*junk.pt"):
        train(_config(store, init_from=str(junk)), tmp_path / "junk", progress=False)
    assert not (tmp_path / "other" / "last.pt").exists() and not (tmp_path / "junk" / "last.pt").exists()
    # the command line: --init-from
    out = tmp_path / "cli"
    assert cli_main(["train", "--model", "xionet", "--preset", "cpu", "--data", str(store.root), "--epochs", "1",
                     "--max-windows", "32", "--batch-size", "16", "--init-from", str(parent.checkpoint),
                     "--out", str(out), "--no-progress"]) == 0
    assert read_checkpoint(out / "last.pt")["provenance"]["init_from"]["path"] == str(parent.checkpoint.resolve())


def test_sampler_shards_cover_the_epoch_subset():
    full = EpochSampler(103, seed=1, max_items=50)
    full.set_epoch(4)
    shards = [EpochSampler(103, seed=1, max_items=50, rank=r, world=3) for r in range(3)]
    for s in shards:
        s.set_epoch(4)
    got = [i for s in shards for i in s.indices()]
    assert set(got) == set(full.indices()) and len(got) == 51 and all(len(s) == 17 for s in shards)
    other = EpochSampler(103, seed=1, max_items=50)
    other.set_epoch(5)
    assert other.indices() != full.indices()


def test_config_from_toml_and_errors(tmp_path, store):
    path = tmp_path / "train.toml"
    path.write_text(f'[train]\nmodel = "xionet"\npreset = "cpu_no_dual"\ndata = ["{store.root}"]\nepochs = 2\n'
                    '[train.overrides]\ndropout = 0.0\n[train.augment]\nrandom_yaw = true\n')
    cfg = load_train_config(path)
    assert cfg.preset == "cpu_no_dual" and cfg.overrides == {"dropout": 0.0} and cfg.augment.random_yaw
    assert cfg.lr == 1e-4 and cfg.batch_size == 128  # the paper's defaults
    path.write_text('[train]\nschedular = "cosine"\n')
    with pytest.raises(ConfigError, match="schedular"):
        load_train_config(path)
    path.write_text('[train]\nscheduler = "linear"\n')
    with pytest.raises(ConfigError, match=str(path)):
        load_train_config(path)
    with pytest.raises(ConfigError, match="task"):
        train(TrainConfig(model="classifier", data=(str(store.root),), task="regressor"), tmp_path / "x",
              progress=False)
    plain = [n for n in registry.names("regressor") if not registry.get(n).has_covariance]
    if plain:  # a model without an uncertainty head cannot train on a Gaussian loss
        with pytest.raises(ConfigError, match="covariance head"):
            train(TrainConfig(model=plain[0], data=(str(store.root),), loss="tlio_nll"), tmp_path / "y",
                  progress=False)


def test_cli_models_and_train(store, tmp_path, capsys):
    assert cli_main(["models", "--json", "--model", "classifier"]) == 0
    rows = json.loads(capsys.readouterr().out)
    by = {(r["model"], r["preset"]): r for r in rows}
    assert by[("classifier", "cpu")]["parameters"] < by[("classifier", "paper")]["parameters"]
    assert by[("classifier", "paper")]["macs_per_window"] * 2 == by[("classifier", "paper")]["flops_per_window"]
    assert cli_main(["models", "--model", "classifier"]) == 0
    assert "classifier" in capsys.readouterr().out
    out = tmp_path / "run"
    rc = cli_main(["train", "--model", "xionet", "--preset", "cpu", "--data", str(store.root), "--epochs", "1",
                   "--max-windows", "32", "--batch-size", "16", "--out", str(out), "--no-progress"])
    assert rc == 0 and (out / "best.pt").is_file() and (out / "last.pt").is_file()
    assert "best checkpoint" in capsys.readouterr().out
    assert cli_main(["train", "--model", "nope", "--data", str(store.root), "--out", str(tmp_path / "b")]) == 2
    assert "unknown model 'nope'" in capsys.readouterr().err
    assert cli_main(["train", "--model", "xionet", "--out", str(tmp_path / "c")]) == 2


DDP_SCRIPT = """
import sys, torch
sys.path.insert(0, {tests!r})
torch.set_num_threads(1)
from xionet_sim.train.config import TrainConfig
from xionet_sim.train.trainer import train
cfg = TrainConfig(model="xionet", preset="cpu", data=({store!r},), epochs=2, batch_size=8, max_windows_per_epoch=32,
                  val_stride=100, lr=1e-3, device="cpu")
r = train(cfg, {out!r}, progress=False)
import os, pathlib
pathlib.Path({out!r}, "done" + os.environ["RANK"]).write_text(f"{{torch.distributed.is_initialized()}} {{len(r.history)}}")
"""


@pytest.mark.slow
def test_ddp_two_processes_on_cpu(store, tmp_path):
    script = tmp_path / "ddp_train.py"
    script.write_text(DDP_SCRIPT.format(tests=str(REPO / "tests"), store=str(store.root), out=str(tmp_path / "run")))
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
                           str(script)], check=False, capture_output=True, text=True, timeout=170, env=env, cwd=REPO)
    assert proc.returncode == 0, proc.stderr[-3000:]
    for rank in (0, 1):  # both ranks finished every epoch and left the process group
        assert (tmp_path / "run" / f"done{rank}").read_text() == "False 2"
    meta = read_checkpoint(tmp_path / "run" / "last.pt")
    assert meta["epoch"] == 1 and len(meta["history"]) == 2
