"""Per-channel input standardisation stored in the model, and the covariance heads' variance floor.

Every network built by :func:`xionet_sim.models.registry.build` carries an :class:`InputNorm`
submodule ``input_norm`` whose buffers ``mean`` and ``std`` ([6, 1]: gyro xyz, accel xyz) are
applied to the input window before the network's own ``forward`` (a forward pre-hook, attached
by the registry). The buffers are part of the ``state_dict``, so a checkpoint carries them and
every inference path that rebuilds the model through the registry -- the evaluation pipeline,
the online Odometer, the ONNX export (tracing runs the hook) -- standardises the same way as
training did. A fresh model's buffers are the identity (mean 0, std 1); the trainer fits them
on the training windows at the start of a fresh run (``TrainConfig.input_norm_windows``).
Checkpoints written before the buffers existed (format 1) load with the identity.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

CHANNELS = 6
"""Gyro xyz then accel xyz: the project-wide window layout."""
STD_MIN = 1e-3
"""Smallest fitted std (channel units): a constant channel is centred, not blown up."""
VAR_FLOOR = 1e-4
"""Variance floor (m^2) of every learned covariance head, per axis: (1 cm)^2. A 1 s displacement
is never known better than about a centimetre (integration, timing, target noise), and without a
floor the Gaussian term rewards driving the variance of well-fit windows towards 0, which the
EKF then trusts blindly."""
LOG_VAR_FLOOR = math.log(VAR_FLOOR)


class InputNorm(nn.Module):
    """``(x - mean) / std`` per channel of a [B, C, W] window; identity until fitted."""

    def __init__(self, channels: int = CHANNELS):
        super().__init__()
        self.register_buffer("mean", torch.zeros(channels, 1))
        self.register_buffer("std", torch.ones(channels, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std

    @torch.no_grad()
    def fit(self, windows: torch.Tensor) -> None:
        """Set the buffers to the per-channel mean and std of ``windows`` [N, C, W]."""
        x = windows.to(self.mean.dtype).transpose(0, 1).reshape(windows.shape[1], -1)
        self.mean.copy_(x.mean(1, keepdim=True))
        self.std.copy_(x.std(1, keepdim=True).clamp_min(STD_MIN))


def _normalize_input(module: nn.Module, args: tuple) -> tuple:
    return (module.input_norm(args[0]),) + tuple(args[1:])


def attach_input_norm(model: nn.Module, channels: int = CHANNELS) -> nn.Module:
    """Give ``model`` an identity ``input_norm`` applied before its forward; returns ``model``."""
    model.input_norm = InputNorm(channels)
    model.register_forward_pre_hook(_normalize_input)
    return model


def floor_log_var(log_var: torch.Tensor) -> torch.Tensor:
    """``log(exp(log_var) + VAR_FLOOR)``: a smooth floor, so that the loss, the covariance and the
    EKF all see a variance of at least :data:`VAR_FLOOR`. Written with softplus (stable, and an
    ONNX operator, which ``logaddexp`` is not)."""
    return LOG_VAR_FLOOR + F.softplus(log_var - LOG_VAR_FLOOR)
