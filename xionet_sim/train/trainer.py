"""The training loop for every registered model: regressors and the platform classifier.

Reproducibility is by construction rather than by bookkeeping: at the start of epoch ``e``
the trainer reseeds torch's global generator (dropout), the data sampler's permutation and
the dataset's augmentation from ``(seed, e)``. Everything that carries from one epoch to the
next (weights, optimiser, LR schedule, early-stopping counters, history) is in ``last.pt``,
written atomically after every epoch, so a run killed at any point and resumed from
``last.pt`` repeats the lost epoch bit for bit and ends with the same weights as an
uninterrupted run (on CPU with ``deterministic = true``).

Multi-process training: launched by ``torchrun`` (``WORLD_SIZE`` > 1 in the environment) the
trainer joins the process group (gloo on CPU, nccl on CUDA), wraps the model in
DistributedDataParallel, gives every rank its shard of the epoch's windows, and lets only
rank 0 write files. Validation runs the full validation set on every rank (identical weights
give identical numbers, so no reduction is needed and every rank takes the same early-stopping
and LR decisions). A single process never touches ``torch.distributed``.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
import torch.nn.functional as F
from torch import nn
from torch.utils.data import DataLoader, Dataset, Sampler

from .. import lifecycle
from ..config import to_dict
from ..data.store import atomic_path, write_json_atomic
from ..errors import ConfigError, ModelError, TrainingError
from ..models import losses, registry
from .checkpoint import _one_line, load_weights, read_checkpoint, save_checkpoint, unwrap
from .config import TrainConfig

INIT_STREAM = 3
"""Seed stream of the weight initialisation (0: dropout, 1: shuffling, 2: loader workers)."""
SIGMA_BOUND = 3.0
"""Coverage metric: fraction of error components within this many predicted sigmas."""
LAST, BEST = "last.pt", "best.pt"
HISTORY_FIELDS = ("epoch", "train_loss", "val_loss", "lr", "time_s", "val_disp_error_m", "val_coverage_3sigma",
                  "val_accuracy")
RESUME_FREE_FIELDS = ("epochs", "num_workers", "device")
"""Config fields a resumed run may change (extend the run, load with more workers, move device)."""


@dataclass
class TrainResult:
    """``best_score``: the best value of ``monitor`` (the history column that chose ``best.pt``)."""

    checkpoint: Path
    best_score: float
    history: list[dict[str, Any]] = field(default_factory=list)
    last_checkpoint: Path | None = None
    stopped_early: bool = False
    monitor: str = "val_loss"


# ---- seeding and sampling -------------------------------------------------------------------

def epoch_seed(seed: int, epoch: int, stream: int = 0) -> int:
    """A 63-bit seed for (run seed, epoch, stream): independent streams for dropout, shuffling."""
    return int(np.random.SeedSequence([int(seed), int(epoch), int(stream)]).generate_state(2, np.uint64)[0] >> 1)


class EpochSampler(Sampler[int]):
    """Per-epoch window indices: a seeded permutation (or evenly spaced subset), optionally
    capped at ``max_items``, and sharded over ``world`` ranks (padded by wrapping, as
    DistributedSampler does, so every rank runs the same number of steps)."""

    def __init__(self, n: int, seed: int, shuffle: bool = True, max_items: int = 0, rank: int = 0, world: int = 1):
        self.n, self.seed, self.shuffle = int(n), int(seed), shuffle
        self.max_items = int(max_items) if max_items and max_items < n else int(n)
        self.rank, self.world = rank, world
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def indices(self) -> list[int]:
        if self.shuffle:
            g = torch.Generator().manual_seed(epoch_seed(self.seed, self.epoch, 1))
            idx = torch.randperm(self.n, generator=g)[: self.max_items].tolist()
        else:
            idx = np.unique(np.linspace(0, self.n - 1, self.max_items).round().astype(int)).tolist()
        if self.world > 1:
            total = math.ceil(len(idx) / self.world) * self.world
            idx = (idx * math.ceil(total / len(idx)))[:total][self.rank::self.world]
        return idx

    def __iter__(self) -> Iterator[int]:
        return iter(self.indices())

    def __len__(self) -> int:
        return math.ceil(self.max_items / self.world) if self.world > 1 else self.max_items


# ---- data -------------------------------------------------------------------------------------

class _Concat(Dataset):
    """Several WindowDatasets (one per store) as one, keeping ``platforms`` and ``set_epoch``."""

    def __init__(self, parts: list):
        self.parts = parts
        self.platforms = parts[0].platforms
        self.offsets = np.cumsum([0] + [len(p) for p in parts])

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def __getitem__(self, k: int) -> dict:
        i = int(np.searchsorted(self.offsets, k, side="right") - 1)
        return self.parts[i][k - int(self.offsets[i])]

    def set_epoch(self, epoch: int) -> None:
        for p in self.parts:
            p.set_epoch(epoch)


def build_datasets(config: TrainConfig) -> tuple[Dataset, Dataset | None, dict[str, Any]]:
    """Train and validation WindowDatasets of ``config.data`` and their provenance record."""
    from ..data.dataset import WindowDataset
    from ..data.store import MANIFEST, DatasetStore
    from ..data.windows import WindowSpec

    if not config.data:
        raise ConfigError("train config: field 'data' is empty; give at least one store directory")
    stores = [DatasetStore(d) for d in config.data]
    platforms = config.platforms or tuple(sorted({e.platform for s in stores for e in s.entries.values()}))
    spec_train = WindowSpec(length=200, stride=config.window_stride)
    spec_val = WindowSpec(length=200, stride=config.val_stride or config.window_stride)

    def make(split: str, spec, augment, seed) -> Dataset:
        parts = [WindowDataset(s, split=split, spec=spec, platforms=platforms, attitude=config.attitude,
                               augment=augment, seed=seed) for s in stores if s.names(split=split)]
        if not parts:
            raise TrainingError(f"stores {list(config.data)}: split '{split}' has no sequences")
        return parts[0] if len(parts) == 1 else _Concat(parts)

    train_ds = make(config.train_split, spec_train, config.augment, config.seed)
    val_ds = make(config.val_split, spec_val, None, config.seed) if config.val_split else None
    provenance = {
        "stores": [{"path": str(Path(s.root).resolve()),
                    "manifest_sha256": hashlib.sha256((Path(s.root) / MANIFEST).read_bytes()).hexdigest()}
                   for s in stores],
        "platforms": list(platforms),
        "splits": {split: _sequence_names(ds) for split, ds in ((config.train_split, train_ds),
                                                                 (config.val_split, val_ds)) if ds is not None},
    }
    return train_ds, val_ds, provenance


def _sequence_names(ds) -> list[str]:
    if hasattr(ds, "parts"):
        return [n for p in ds.parts for n in _sequence_names(p)]
    return list(getattr(ds, "sequence_names", []))


# ---- the loop ---------------------------------------------------------------------------------

@dataclass
class _Dist:
    rank: int = 0
    world: int = 1
    local_rank: int = 0
    initialised_here: bool = False

    @property
    def main(self) -> bool:
        return self.rank == 0


def _setup_distributed(device: torch.device) -> tuple[_Dist, torch.device]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return _Dist(), device
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    if device.type == "cuda":
        device = torch.device("cuda", local_rank)
        torch.cuda.set_device(device)
    here = not dist.is_initialized()
    if here:
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return _Dist(dist.get_rank(), dist.get_world_size(), local_rank, here), device


def _resolve_device(name: str) -> torch.device:
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("train config: field 'device' is 'cuda' but CUDA is not available")
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    return torch.device(name)


def _platform_count(ds) -> int:
    platforms = getattr(ds, "platforms", None)
    if not platforms:
        raise TrainingError("classifier training needs a dataset with a 'platforms' tuple")
    return len(platforms)


class _Objective:
    """The task's loss and its validation metrics."""

    def __init__(self, task: str, loss_name: str, params: dict, detach_epochs: int):
        self.task, self.loss_name, self.params, self.detach_epochs = task, loss_name, dict(params), detach_epochs
        self.fn = None if task == "classifier" else losses.get_loss(loss_name)

    def __call__(self, out, batch, epoch: int) -> torch.Tensor:
        if self.task == "classifier":
            return F.cross_entropy(out, batch["platform"])
        kw = dict(self.params)
        if self.loss_name == "tlio_nll":
            kw["detach_var"] = epoch < self.detach_epochs
        return self.fn(out, batch["y"], **kw)

    def first_candidate_epoch(self, epochs: int) -> int:
        """The first epoch whose weights may become ``best.pt``: not one whose variance is still
        detached (its covariance head is as initialised, sigma = 1 m on every window, and the EKF
        would fuse that), unless no epoch is left after the detached ones."""
        return min(self.detach_epochs, epochs - 1) if self.loss_name == "tlio_nll" else 0

    def metrics(self, out, batch) -> dict[str, float]:
        """Sums over the batch (divided by counts by the caller)."""
        if self.task == "classifier":
            return {"correct": float((out.argmax(-1) == batch["platform"]).sum())}
        err = out["disp"] - batch["y"]
        m = {"disp_error": float(err.norm(dim=-1).sum())}
        if "cov" in out:
            sigma = torch.diagonal(out["cov"], dim1=-2, dim2=-1).sqrt()
            m["covered"] = float((err.abs() <= SIGMA_BOUND * sigma).float().mean(-1).sum())
        return m


def _to(batch: dict, device: torch.device) -> dict:
    return {k: (v.to(device, non_blocking=True) if torch.is_tensor(v) else v) for k, v in batch.items()}


def _loader(ds, sampler, config: TrainConfig, epoch: int) -> DataLoader:
    g = torch.Generator().manual_seed(epoch_seed(config.seed, epoch, 2))  # worker base seeds
    return DataLoader(ds, batch_size=config.batch_size, sampler=sampler, num_workers=config.num_workers,
                      generator=g, pin_memory=False, drop_last=False,
                      worker_init_fn=lifecycle.torch_worker_init if config.num_workers > 0 else None)


def train(config: TrainConfig, out_dir: str | Path, resume: bool = False, progress: bool = True,
          datasets: tuple[Dataset, Dataset | None] | None = None) -> TrainResult:
    """Train ``config.model`` and write ``last.pt``, ``best.pt``, ``history.csv/json`` to ``out_dir``.

    ``datasets`` = ``(train, val)`` bypasses ``config.data`` (programmatic use and tests); items
    must be the WindowDataset dicts. ``resume=True`` continues from ``out_dir/last.pt`` and is
    an error when there is none (a mistyped ``--out`` must not start a new run in place of the
    resumed one); without it an existing ``last.pt`` is an error, never overwritten.
    DataLoader workers (``num_workers`` > 0) follow :mod:`xionet_sim.lifecycle`.
    """
    out_dir = Path(out_dir)
    device = _resolve_device(config.device)
    dist_info, device = _setup_distributed(device)
    prev_det = torch.are_deterministic_algorithms_enabled()
    prev_warn = torch.is_deterministic_algorithms_warn_only_enabled()
    if config.deterministic:
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
        torch.use_deterministic_algorithms(True, warn_only=True)
    try:
        return _train(config, out_dir, resume, progress, datasets, device, dist_info)
    finally:
        torch.use_deterministic_algorithms(prev_det, warn_only=prev_warn)
        if dist_info.initialised_here:
            dist.destroy_process_group()


def _train(config, out_dir, resume, progress, datasets, device, dist_info: _Dist) -> TrainResult:
    last_path, best_path = out_dir / LAST, out_dir / BEST
    if last_path.exists() and not resume:
        raise TrainingError(f"{last_path}: a run exists in {out_dir}; pass --resume to continue it or choose another --out")
    if resume and not last_path.is_file():
        raise TrainingError(f"{last_path}: no checkpoint to resume in {out_dir}; check --out, or leave out --resume "
                            "to start a new run")

    entry = registry.get(config.model)
    task = entry.kind if config.task == "auto" else config.task
    if task != entry.kind:
        raise ConfigError(f"train config: field 'task' is '{task}' but model '{config.model}' is a {entry.kind}")
    if datasets is None:
        train_ds, val_ds, provenance = build_datasets(config)
    else:
        train_ds, val_ds = datasets
        provenance = {"stores": "in-memory datasets passed to train()",
                      "platforms": list(getattr(train_ds, "platforms", ()) or ()),
                      "splits": {"train": _sequence_names(train_ds),
                                 **({"val": _sequence_names(val_ds)} if val_ds is not None else {})}}
    if len(train_ds) == 0:
        raise TrainingError("the training split has no windows")

    overrides = dict(config.overrides)
    if task == "classifier":
        k = _platform_count(train_ds)
        if overrides.setdefault("n_platforms", k) != k:
            raise ConfigError(f"train config: overrides.n_platforms = {overrides['n_platforms']} but the data has {k} platforms")
    loss_name = config.loss
    if task == "regressor":
        if loss_name == "auto":
            loss_name = "huber_gaussian" if entry.has_covariance else "mse"
        losses.get_loss(loss_name)
        if loss_name in losses.NEEDS_COVARIANCE and not entry.has_covariance:
            raise ConfigError(f"train config: field 'loss' is '{loss_name}' but model '{config.model}' has no covariance head")
        try:
            losses.check_loss_params(loss_name, config.loss_params)
        except ConfigError as exc:
            raise ConfigError(f"train config: {exc}") from None
    else:
        if config.loss_params:
            raise ConfigError("train config: field 'loss_params' is set but a classifier trains with cross-entropy, "
                              "which takes none")
        loss_name = "cross_entropy"
    objective = _Objective(task, loss_name, config.loss_params, round(config.tlio_detach_fraction * config.epochs))
    monitor = _monitor_of(config, task, val_ds is not None)

    sampler = EpochSampler(len(train_ds), config.seed, True, config.max_windows_per_epoch, dist_info.rank,
                           dist_info.world)
    steps_per_epoch = math.ceil(len(sampler) / config.batch_size)
    torch.manual_seed(epoch_seed(config.seed, 0, INIT_STREAM))  # initialisation
    model = registry.build(config.model, config.preset, **overrides).to(device)
    if not resume and config.init_from:
        provenance["init_from"] = init_from_checkpoint(model, config, overrides)
    elif not resume and config.input_norm_windows and task == "regressor":  # see TrainConfig.input_norm_windows
        fit_input_norm(model, train_ds, config.input_norm_windows)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    scheduler = make_scheduler(optimizer, config, steps_per_epoch)
    per_step = scheduler if config.scheduler == "warmup_cosine" else None  # stepped by _train_epoch

    state = {"epoch": -1, "best_score": math.inf, "best_epoch": -1, "bad_epochs": 0, "history": [],
             "stopped_early": False}
    if resume:
        ck = read_checkpoint(last_path, device)
        _check_resumable(ck, config, last_path)
        load_weights(model, ck)
        optimizer.load_state_dict(ck["optimizer"])
        if scheduler is not None and ck.get("scheduler") is not None:
            scheduler.load_state_dict(ck["scheduler"])
        state.update(ck["trainer"])
        torch.set_rng_state(ck["rng"]["torch"].cpu())

    if dist_info.world > 1:
        model = nn.parallel.DistributedDataParallel(model, device_ids=[device.index] if device.type == "cuda" else None)

    val_sampler = EpochSampler(len(val_ds), config.seed, False, config.max_val_windows) if val_ds is not None else None
    meta_common = {"kind": task, "platforms": provenance["platforms"], "config": to_dict(config),
                   "provenance": provenance, "loss": loss_name}

    for epoch in range(state["epoch"] + 1, config.epochs):
        if state["stopped_early"]:
            break
        t0 = time.perf_counter()
        torch.manual_seed(epoch_seed(config.seed, epoch, 0))  # dropout stream of this epoch
        sampler.set_epoch(epoch)
        if hasattr(train_ds, "set_epoch"):
            train_ds.set_epoch(epoch)
        lr = optimizer.param_groups[0]["lr"]
        train_loss = _train_epoch(model, _loader(train_ds, sampler, config, epoch), objective, optimizer, config,
                                  epoch, device, progress and dist_info.main, dist_info, per_step)
        row: dict[str, Any] = {"epoch": epoch, "train_loss": train_loss, "lr": lr,  # lr at the epoch's start
                               "steps": steps_per_epoch}  # optimiser steps this epoch
        if val_ds is not None:
            row.update(evaluate(model, _loader(val_ds, val_sampler, config, epoch), objective, epoch, device))
        monitored = row[monitor]
        if isinstance(scheduler, torch.optim.lr_scheduler.ReduceLROnPlateau):
            scheduler.step(monitored)
        elif scheduler is not None and per_step is None:
            scheduler.step()
        candidate = epoch >= objective.first_candidate_epoch(config.epochs)
        improved = candidate and monitored < state["best_score"]
        if improved:
            state.update(best_score=monitored, best_epoch=epoch, bad_epochs=0)
        elif candidate:
            state["bad_epochs"] += 1
        if config.patience and state["bad_epochs"] >= config.patience:
            state["stopped_early"] = True
        row["time_s"] = time.perf_counter() - t0
        state["history"].append(row)
        state["epoch"] = epoch
        if dist_info.main:
            meta = {**meta_common, "epoch": epoch, "history": state["history"], "trainer": dict(state),
                    "optimizer": optimizer.state_dict(),
                    "scheduler": scheduler.state_dict() if scheduler is not None else None,
                    "rng": {"torch": torch.get_rng_state()}}
            if improved:
                save_checkpoint(best_path, model, name=config.model, preset=config.preset, overrides=overrides, **meta)
            save_checkpoint(last_path, model, name=config.model, preset=config.preset, overrides=overrides, **meta)
            write_history(out_dir, state["history"])
            if progress:
                _print_epoch(row)
        if dist_info.world > 1:
            dist.barrier()
    return TrainResult(checkpoint=best_path, best_score=float(state["best_score"]), history=state["history"],
                       last_checkpoint=last_path, stopped_early=bool(state["stopped_early"]), monitor=monitor)


def _monitor_of(config: TrainConfig, task: str, has_val: bool) -> str:
    """The history column that picks ``best.pt`` (see ``TrainConfig.monitor``)."""
    if not has_val:
        return "train_loss"
    if config.monitor == "auto":
        return "val_disp_error_m" if task == "regressor" else "val_loss"
    if config.monitor == "val_disp_error_m" and task != "regressor":
        raise ConfigError(f"train config: field 'monitor' is 'val_disp_error_m' but a {task} has no displacement")
    return config.monitor


def warmup_cosine_factor(step: int, total: int, warmup: int) -> float:
    """LR multiplier at optimiser step ``step`` of ``total``: linear from 1/(warmup+1) up to 1
    over the first ``warmup`` steps, then a cosine from 1 down to 0 at step ``total``."""
    if step < warmup:
        return (step + 1) / (warmup + 1)
    span = max(total - warmup, 1)
    return 0.5 * (1.0 + math.cos(math.pi * min(step - warmup, span) / span))


def make_scheduler(optimizer, config: TrainConfig, steps_per_epoch: int):
    """The LR schedule of ``config.scheduler`` (None for ``"none"``)."""
    if config.scheduler == "plateau":
        return torch.optim.lr_scheduler.ReduceLROnPlateau(optimizer, factor=config.plateau_factor,
                                                          patience=config.plateau_patience)
    if config.scheduler == "cosine":
        return torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=config.epochs)
    if config.scheduler == "warmup_cosine":
        total = config.epochs * steps_per_epoch
        warmup = int(config.warmup_fraction * total)
        return torch.optim.lr_scheduler.LambdaLR(optimizer, lambda step: warmup_cosine_factor(step, total, warmup))
    return None


@torch.no_grad()
def fit_input_norm(model: nn.Module, ds: Dataset, max_windows: int) -> None:
    """Fit ``model.input_norm`` on up to ``max_windows`` evenly spaced training windows (as the
    network sees them in epoch 0, augmentation included)."""
    if hasattr(ds, "set_epoch"):
        ds.set_epoch(0)
    idx = EpochSampler(len(ds), 0, shuffle=False, max_items=max_windows).indices()
    unwrap(model).input_norm.fit(torch.stack([torch.as_tensor(ds[i]["x"]) for i in idx]))


def init_from_checkpoint(model: nn.Module, config: TrainConfig, overrides: dict[str, Any]) -> dict[str, str]:
    """Load ``config.init_from``'s weights into the freshly built ``model`` (fine-tuning) and
    return its provenance record; a checkpoint of another model, preset or overrides is a
    config error (its weights would not fit, or would fit a different network)."""
    path = Path(config.init_from)
    try:
        ck = read_checkpoint(path)
    except ModelError as exc:
        raise ConfigError(f"train config: field 'init_from': {exc}") from None
    theirs = (ck["model"], ck["preset"], _plain(dict(ck["overrides"])))
    ours = (config.model, config.preset, _plain(dict(overrides)))
    if theirs != ours:
        raise ConfigError(f"train config: field 'init_from' is {str(path)!r}, a checkpoint of model/preset/overrides "
                          f"{theirs[0]}/{theirs[1]} {theirs[2]}; this run trains {ours[0]}/{ours[1]} {ours[2]}")
    try:
        load_weights(model, ck)
    except RuntimeError as exc:
        raise ConfigError(f"train config: field 'init_from' is {str(path)!r}, whose 'state_dict' does not fit "
                          f"{config.model}/{config.preset} ({_one_line(exc)})") from None
    return {"path": str(path.resolve()), "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
            "epoch": str(ck.get("epoch"))}


def _print_epoch(row: dict[str, Any]) -> None:
    from tqdm import tqdm

    parts = [f"epoch {row['epoch']}", f"train {row['train_loss']:.5g}"]
    parts += [f"{k.replace('_', ' ')} {row[k]:.4g}" for k in HISTORY_FIELDS if k.startswith("val_") and k in row]
    parts += [f"lr {row['lr']:.2g}", f"{row['time_s']:.1f} s"]
    tqdm.write(", ".join(parts))


def _check_resumable(ck: dict, config: TrainConfig, path: Path) -> None:
    saved = dict(ck.get("config", {}))
    now = to_dict(config)
    diff = sorted(k for k in set(saved) | set(now)
                  if k not in RESUME_FREE_FIELDS and _plain(saved.get(k)) != _plain(now.get(k)))
    if diff:
        raise TrainingError(f"{path}: cannot resume, config field(s) {diff} differ from the checkpoint's")


def _plain(v):
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    return v


def _train_epoch(model, loader, objective, optimizer, config, epoch, device, show, dist_info: _Dist,
                 step_scheduler=None) -> float:
    """One pass over ``loader``; ``step_scheduler`` (a per-step LR schedule) steps after every update."""
    from tqdm import tqdm

    model.train()
    total, count = torch.zeros((), dtype=torch.float64), 0
    bar = tqdm(loader, desc=f"epoch {epoch}", leave=False, disable=not show, dynamic_ncols=True)
    for step, batch in enumerate(bar):
        batch = _to(batch, device)
        loss = objective(model(batch["x"]), batch, epoch)
        if not torch.isfinite(loss):
            raise TrainingError(f"loss became {loss.item()} at epoch {epoch}, step {step}: training diverged "
                                "(lower lr, enable grad_clip, or check the data)")
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if config.grad_clip > 0:
            nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
        optimizer.step()
        if step_scheduler is not None:
            step_scheduler.step()
        n = batch["x"].shape[0]
        total += loss.detach().double().cpu() * n
        count += n
        bar.set_postfix(loss=f"{loss.item():.4g}")
    if dist_info.world > 1:
        both = torch.tensor([float(total), float(count)], dtype=torch.float64, device=device)
        dist.all_reduce(both)
        total, count = both[0].cpu(), int(both[1])
    return float(total) / max(count, 1)


@torch.no_grad()
def evaluate(model, loader, objective, epoch: int, device) -> dict[str, float]:
    """Validation loss and metrics: mean displacement error (m) and 3-sigma coverage for
    regressors (coverage: share of error components within 3 predicted marginal sigmas),
    accuracy for the classifier."""
    model.eval()
    sums: dict[str, float] = {}
    loss_sum, n = 0.0, 0
    for batch in loader:
        batch = _to(batch, device)
        out = model(batch["x"])
        b = batch["x"].shape[0]
        loss_sum += float(objective(out, batch, epoch)) * b
        n += b
        for k, v in objective.metrics(out, batch).items():
            sums[k] = sums.get(k, 0.0) + v
    n = max(n, 1)
    row = {"val_loss": loss_sum / n}
    if "correct" in sums:
        row["val_accuracy"] = sums["correct"] / n
    if "disp_error" in sums:
        row["val_disp_error_m"] = sums["disp_error"] / n
    if "covered" in sums:
        row["val_coverage_3sigma"] = sums["covered"] / n
    return row


def write_history(out_dir: Path, history: list[dict[str, Any]]) -> None:
    """``history.json`` (list of rows) and ``history.csv`` (one row per epoch), both atomic."""
    write_json_atomic(out_dir / "history.json", history)
    with atomic_path(out_dir / "history.csv", ".csv") as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=HISTORY_FIELDS, extrasaction="ignore")
        w.writeheader()
        for row in history:
            w.writerow({k: row.get(k, "") for k in HISTORY_FIELDS})


def history_of(out_dir: str | Path) -> list[dict[str, Any]]:
    return json.loads((Path(out_dir) / "history.json").read_text())
