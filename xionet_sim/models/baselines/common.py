"""Pieces every baseline shares: the window length, per-frame velocity -> window displacement,
and the diagonal-covariance output. (Parameter and FLOP counts live in :mod:`xionet_sim.models.flops`.)

Published RoNIN-family models regress (mean or per-frame) 2-D velocity. This project's common
target is the 3-D displacement over the 1 s window in the network frame, which equals the mean
velocity over the window times its duration, so velocity models end in :func:`velocity_to_displacement`.
"""

from __future__ import annotations

import torch

from ..normalize import floor_log_var

WINDOW = 200
"""Samples per window (1 s at 200 Hz), the project-wide input length."""
RATE_HZ = 200.0
"""IMU rate the window is sampled at (Hz)."""
WINDOW_S = WINDOW / RATE_HZ
"""Window duration (s): displacement = mean velocity x WINDOW_S."""
IN_CHANNELS = 6
"""Gyro xyz then accel xyz."""
OUT_DIM = 3
"""3-D displacement (m)."""


def conv_out_len(n: int, kernel: int, stride: int = 1, padding: int = 0, dilation: int = 1) -> int:
    """Output length of a 1-D convolution or pooling (the formula in torch.nn.Conv1d's docs)."""
    return (n + 2 * padding - dilation * (kernel - 1) - 1) // stride + 1


def velocity_to_displacement(vel: torch.Tensor, window_s: float = WINDOW_S) -> torch.Tensor:
    """[B, T, 3] per-frame velocity (m/s) -> [B, 3] displacement over the window (m).

    The rectangle rule on a uniform grid: sum(v_k * dt) with dt = window_s / T, i.e. mean(v) * window_s.
    """
    return vel.mean(dim=1) * window_s


def diagonal_output(disp: torch.Tensor, log_var: torch.Tensor) -> dict[str, torch.Tensor]:
    """The output dict of an uncertainty model: displacement, per-axis log-variance, diagonal SPD covariance.

    ``log_var`` is the head's raw output; it is floored (:func:`~..normalize.floor_log_var`, a
    variance of at least (1 cm)^2) before the loss, the covariance and the EKF see it.
    """
    log_var = floor_log_var(log_var)
    return {"disp": disp, "log_var": log_var, "cov": torch.diag_embed(torch.exp(log_var))}
