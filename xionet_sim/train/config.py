"""Training configuration: one dataclass whose defaults are the paper's settings.

Loadable from TOML (a ``[train]`` table, or the file's top level)::

    [train]
    model = "xionet"
    preset = "cpu"
    data = ["runs/store"]
    epochs = 20
    max_windows_per_epoch = 20000
    [train.overrides]
    covariance = "full"
    [train.augment]
    random_yaw = true
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..config import load_toml
from ..data.dataset import Augment
from ..errors import ConfigError

TASKS = ("auto", "regressor", "classifier")
SCHEDULERS = ("plateau", "cosine", "warmup_cosine", "none")
MONITORS = ("auto", "val_loss", "val_disp_error_m")
DEVICES = ("auto", "cpu", "cuda")


@dataclass
class TrainConfig:
    """What to train, on what, and how.

    Attributes:
        model, preset, overrides: the registry entry, its preset, and keyword overrides of it
            (e.g. ``{"dual_stage": false}``). A classifier's ``n_platforms`` is set from the data.
        task: ``"auto"`` takes the registry entry's kind ("regressor" or "classifier").
        data: store directories; several stores are concatenated (same platform list).
        train_split, val_split: store splits; ``val_split = ""`` trains without validation
            (early stopping and the plateau schedule then watch the training loss).
        platforms: keep only these platforms, in this order (the classifier's label order);
            empty: every platform in the data, sorted.
        attitude: attitude used to build windows, ``"gt"`` (the paper's training) or ``"device"``.
        window_stride: samples between training window starts (10, RoNIN/TLIO).
        val_stride: samples between validation window starts (0: same as ``window_stride``).
        loss: ``"auto"`` (regressors with a covariance head: ``huber_gaussian``, the paper's;
            others: ``mse``; classifiers: cross-entropy), or a name from ``models.losses``.
        loss_params: keyword arguments of the loss (``delta``, ``lam``).
        tlio_detach_fraction: share of ``epochs`` (rounded to whole epochs) during which
            ``tlio_nll`` detaches the variance; 0.1 is TLIO's 10 of the paper's 100 epochs, and a
            10-epoch run then trains the covariance head from its second epoch. Epochs with the
            variance detached are not candidates for ``best.pt`` (their covariance head is untrained).
        optimizer: only ``"adam"`` (the paper's). lr 1e-4, weight_decay 0, batch_size 128,
            epochs 100: the paper's.
        monitor: what picks ``best.pt`` and drives early stopping and the plateau schedule:
            ``"val_disp_error_m"`` (mean validation displacement error, what ATE rewards),
            ``"val_loss"``, or ``"auto"``: the displacement error for regressors, the loss for
            the classifier. Without a validation split the training loss is monitored.
        patience: early-stopping patience in epochs without a better monitored value (0: off).
        scheduler: ``"plateau"`` (ReduceLROnPlateau on the monitored value, ``plateau_factor``
            0.1, ``plateau_patience`` 10, as RoNIN/TLIO), ``"cosine"`` (to 0 over ``epochs``,
            stepped per epoch), ``"warmup_cosine"`` (stepped per optimiser step: linear warm-up
            from 0 over ``warmup_fraction`` of all steps, then cosine decay to 0 at the last
            step; the schedule for short runs), or ``"none"``.
        warmup_fraction: share of all optimiser steps spent warming up (``warmup_cosine``), in [0, 1).
        grad_clip: max global gradient norm (0: no clipping; TLIO used 0.1).
        seed: seeds initialisation, shuffling, dropout and augmentation.
        num_workers: DataLoader worker processes (0: load in the training process).
        max_windows_per_epoch: a fresh random subset of this many training windows per epoch
            (0: all) -- the budget knob for CPU runs.
        max_val_windows: evenly spaced subset of validation windows (0: all).
        device: ``"auto"`` (CUDA when available), ``"cpu"`` or ``"cuda"``.
        deterministic: ``torch.use_deterministic_algorithms`` during training (bit-exact CPU runs).
        augment: window augmentations (``data.dataset.Augment``), training split only.
        input_norm_windows: training windows (evenly spaced, augmented as in epoch 0) from which
            a fresh run fits the model's per-channel input standardisation (``model.input_norm``,
            stored in the checkpoint); 0 keeps the identity (raw inputs, as before format 2).
            Regressors only: the classifier keeps the identity (its first BatchNorm standardises
            already, and a fitted input cost it accuracy in test_models_classifier_sim).
        init_from: a checkpoint of the same model, preset and overrides whose weights (input
            standardisation included: the weights were fitted to it) start a fresh run in place
            of the random initialisation: fine-tuning, e.g. a simulation-trained expert on a few
            real recordings. Empty: random initialisation. Ignored on ``resume`` (``last.pt``
            holds the weights then).
    """

    model: str = "xionet"
    preset: str = "cpu"
    overrides: dict[str, Any] = field(default_factory=dict)
    task: str = "auto"
    data: tuple[str, ...] = ()
    train_split: str = "train"
    val_split: str = "val"
    platforms: tuple[str, ...] = ()
    attitude: str = "gt"
    window_stride: int = 10
    val_stride: int = 0
    loss: str = "auto"
    loss_params: dict[str, Any] = field(default_factory=dict)
    tlio_detach_fraction: float = 0.1
    optimizer: str = "adam"
    lr: float = 1e-4
    weight_decay: float = 0.0
    batch_size: int = 128
    epochs: int = 100
    monitor: str = "auto"
    patience: int = 0
    scheduler: str = "plateau"
    warmup_fraction: float = 0.05
    plateau_factor: float = 0.1
    plateau_patience: int = 10
    grad_clip: float = 0.0
    seed: int = 0
    num_workers: int = 0
    max_windows_per_epoch: int = 0
    max_val_windows: int = 0
    device: str = "auto"
    deterministic: bool = True
    augment: Augment = field(default_factory=Augment)
    input_norm_windows: int = 2048
    init_from: str = ""

    def __post_init__(self):
        checks = [
            (self.task in TASKS, "task", f"one of {TASKS}"),
            (self.scheduler in SCHEDULERS, "scheduler", f"one of {SCHEDULERS}"),
            (self.device in DEVICES, "device", f"one of {DEVICES}"),
            (self.optimizer == "adam", "optimizer", "'adam'"),
            (self.lr > 0, "lr", "> 0"),
            (isinstance(self.seed, int) and self.seed >= 0, "seed", "a non-negative integer"),
            (self.batch_size >= 1, "batch_size", ">= 1"),
            (self.epochs >= 1, "epochs", ">= 1"),
            (self.window_stride >= 1, "window_stride", ">= 1"),
            (self.val_stride >= 0, "val_stride", ">= 0"),
            (self.patience >= 0, "patience", ">= 0"),
            (self.grad_clip >= 0, "grad_clip", ">= 0"),
            (self.num_workers >= 0, "num_workers", ">= 0"),
            (self.max_windows_per_epoch >= 0, "max_windows_per_epoch", ">= 0"),
            (self.max_val_windows >= 0, "max_val_windows", ">= 0"),
            (0 < self.plateau_factor < 1, "plateau_factor", "in (0, 1)"),
            (self.monitor in MONITORS, "monitor", f"one of {MONITORS}"),
            (0 <= self.warmup_fraction < 1, "warmup_fraction", "in [0, 1)"),
            (0 <= self.tlio_detach_fraction <= 1, "tlio_detach_fraction", "in [0, 1]"),
            (self.input_norm_windows >= 0, "input_norm_windows", ">= 0"),
        ]
        for ok, name, expected in checks:
            if not ok:
                raise ConfigError(f"train config: field '{name}' is {getattr(self, name)!r}, expected {expected}")
        self.data = tuple(str(d) for d in self.data)
        self.init_from = str(self.init_from)
        self.platforms = tuple(self.platforms)


def load_train_config(path: str | Path) -> TrainConfig:
    """Read a TrainConfig from ``path``: its ``[train]`` table if present, else the top level."""
    return load_toml(TrainConfig, path, "train", optional_table=True)
