"""Platform classifier and the router that sends each IMU window to its platform's expert.

X-IONet's first stage (paper): a small 1-D CNN, 3 x [Conv1d -> BatchNorm -> ReLU -> MaxPool],
Kaiming-normal initialisation, adaptive average pooling over time and a linear layer to one
logit per platform, trained with cross-entropy. Softmax gives each window a platform and a
confidence; the router runs, for every platform present in a batch, that platform's expert on
exactly the windows assigned to it. Adding a platform = its data + retraining this classifier
(``n_platforms`` + 1) + one more expert in the router's dict.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from ..errors import ModelError
from . import registry
from .init import KAIMING_FAN_IN_RELU, init_weights_


class PlatformClassifier(nn.Module):
    """[B, 6, W] network-frame windows -> [B, n_platforms] logits (any W >= 2**len(channels)).

    ``center_horizontal_accel``: subtract each window's mean from its horizontal accelerometer
    channels (x, y of the gravity-aligned frame) before the convolutions. A tilt error of the
    attitude the window was rotated with puts ``g * sin(error)`` there (0.17 m/s^2 per degree)
    and little else does over 1 s, so the mean tells the classifier about the attitude filter
    rather than the platform. Trained on simulated windows rotated by the true attitude, a
    classifier that saw it sent 17 % of a real augmented-reality recording (phone held up,
    mostly still) to the quadruped expert when the windows were rotated by the phone's own
    attitude (2 deg of tilt off the motion capture) and none with the motion-capture attitude;
    an offset of 0.2 m/s^2 on x alone did the same. Needs ``in_channels`` = 6 (gyro, accel).
    """

    def __init__(self, n_platforms: int = 2, channels: Sequence[int] = (32, 64, 128), kernel: int = 7,
                 pool: int = 2, in_channels: int = 6, dropout: float = 0.0, center_horizontal_accel: bool = False):
        super().__init__()
        if center_horizontal_accel and in_channels != 6:
            raise ModelError(f"classifier: center_horizontal_accel needs the 6 window channels, got in_channels={in_channels}")
        self.center_horizontal_accel = bool(center_horizontal_accel)
        if n_platforms < 2:
            raise ModelError(f"classifier: n_platforms must be >= 2, got {n_platforms}")
        if len(channels) != 3:
            raise ModelError(f"classifier: the paper's network has 3 conv blocks, got channels={tuple(channels)}")
        if kernel % 2 == 0:
            raise ModelError(f"classifier: kernel must be odd (same padding), got {kernel}")
        layers: list[nn.Module] = []
        c_in = in_channels
        for c_out in channels:
            layers += [nn.Conv1d(c_in, c_out, kernel, padding=kernel // 2, bias=False), nn.BatchNorm1d(c_out),
                       nn.ReLU(inplace=True), nn.MaxPool1d(pool)]
            c_in = c_out
        self.features = nn.Sequential(*layers)
        self.pool = nn.AdaptiveAvgPool1d(1)
        self.drop = nn.Dropout(dropout)
        self.fc = nn.Linear(c_in, n_platforms)
        self.n_platforms = n_platforms
        self.reset_parameters()

    def reset_parameters(self) -> None:
        init_weights_(self, conv=KAIMING_FAN_IN_RELU, linear=KAIMING_FAN_IN_RELU)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.center_horizontal_accel:
            horizontal = x[:, 3:5]
            x = torch.cat([x[:, :3], horizontal - horizontal.mean(dim=2, keepdim=True), x[:, 5:]], dim=1)
        return self.fc(self.drop(self.pool(self.features(x)).flatten(1)))


class Router(nn.Module):
    """Classifier + one expert per platform; each window goes to its argmax platform's expert.

    ``min_confidence``: windows whose softmax confidence is below it are still routed to the
    argmax expert (there is no better guess), but flagged: the output's ``"low_confidence"``
    [B] bool tensor is True for them, so a caller (the EKF pipeline) can inflate their
    covariance or skip their update. With ``min_confidence=0`` nothing is flagged.

    ``stream``: the windows of successive calls are one stream's, in order (a sequence's
    network-only windows); a window with no gait then keeps the recent moving windows' platform
    (:class:`RoutingMemory`), as the EKF's sources route, so the network-only rungs and the
    pipeline route alike. Build one router per stream.
    """

    def __init__(self, classifier: nn.Module, experts: dict[str, nn.Module], platforms: Sequence[str],
                 min_confidence: float = 0.0, stream: bool = False):
        super().__init__()
        platforms = list(platforms)
        missing = [p for p in platforms if p not in experts]
        if missing:
            raise ModelError(f"router: no expert for platform(s) {missing}; experts: {sorted(experts)}")
        if not 0.0 <= min_confidence <= 1.0:
            raise ModelError(f"router: min_confidence must be in [0, 1], got {min_confidence}")
        self.classifier = classifier
        self.experts = nn.ModuleDict({p: experts[p] for p in platforms})
        self.platforms = platforms
        self.min_confidence = float(min_confidence)
        self.memory = RoutingMemory() if stream else None

    @torch.no_grad()
    def route(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(platform_index [B], confidence [B], probs [B, K])`` from the classifier's softmax."""
        logits = self.classifier(x)
        if logits.shape[-1] != len(self.platforms):
            raise ModelError(f"router: classifier gives {logits.shape[-1]} logits for {len(self.platforms)} platforms")
        probs = torch.softmax(logits, dim=-1)
        confidence, index = probs.max(dim=-1)
        return index, confidence, probs

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        index, confidence, probs = self.route(x)
        if self.memory is not None:
            windows = x.detach().cpu().numpy()
            index = torch.tensor([self.memory.decide(w, int(k)) for w, k in zip(windows, index.tolist())],
                                 dtype=index.dtype, device=index.device)
        out: dict[str, torch.Tensor] = {}
        for k, name in enumerate(self.platforms):
            mask = index == k
            if not bool(mask.any()):
                continue
            part = self.experts[name](x[mask])
            if out and set(part) != set(out):
                raise ModelError(f"router: expert '{name}' returns {sorted(part)}, others {sorted(out)}")
            for key, value in part.items():
                if key not in out:
                    out[key] = value.new_zeros((x.shape[0], *value.shape[1:]))
                out[key][mask] = value
        out["platform"] = index
        out["confidence"] = confidence
        out["probs"] = probs
        out["low_confidence"] = confidence < self.min_confidence
        return out


QUIET_ACCEL_STD = 0.3
"""m/s^2: a window whose accelerometer varies less than this (the norm of its per-axis standard
deviations, network frame) holds no gait. Every gait loads the body at each footfall: walking
people, trotting and walking robots swing their specific force by 1-10 m/s^2 per step, a phone
held still in the hand by 0.1-0.2 m/s^2. Such a window says nothing about the platform: on a
real augmented-reality recording (phone held up, mostly still) the misrouted windows had a
median of 0.19 m/s^2, the correctly routed ones 0.35 m/s^2 (10th percentile 0.22)."""


def quiet_windows(x) -> np.ndarray:
    """[B] bool (or a bool for one [6, W] window): which windows hold no gait (:data:`QUIET_ACCEL_STD`)."""
    a = np.asarray(x, dtype=np.float64)[..., 3:6, :]
    return np.linalg.norm(a.std(axis=-1), axis=-1) < QUIET_ACCEL_STD


HOLD_S = 5.0
"""Seconds of recent moving windows whose majority platform routes a window. A platform does
not change from one second to the next (a phone does not leave a person for a robot mid-stride,
and moving it takes longer than this), while a classifier trained on simulation misroutes
scattered single windows of real data: on the shared real running-pocket recording, classifiers
trained with five seeds on the same simulated set routed 79-99 % of its 1 s windows, with the
errors spread over the whole run. The majority over 5 s lets a true change through within
about 2.5 s."""
HOLD_RATE_HZ = 200.0
"""Sample rate of the window starts the memory is given (the canonical rate of the windows)."""


@dataclass
class RoutingMemory:
    """Per-stream routing: a platform holds for a while. A moving window goes to the majority
    platform that the classifier chose for the stream's moving windows of the last
    :data:`HOLD_S` seconds, itself included (a tie goes to its own choice); a window with no gait
    (:func:`quiet_windows`), where the classifier has nothing to go on, keeps that majority
    (a tie to the most recent). Until a stream's first moving window there is nothing to keep,
    and the classifier decides. ``raw`` keeps the classifier's own choice for every window, so
    a report can give its accuracy beside the routed one. Streaming sources (the EKF's) use it,
    and a :class:`Router` built with ``stream=True``.

    ``decide(x, k, i)``: ``i`` is the window's first sample (at :data:`HOLD_RATE_HZ`); without
    it the windows are taken as consecutive, one window length apart."""

    recent: list[tuple[int, int]] = field(default_factory=list)
    raw: list[int] = field(default_factory=list)
    _next: int = 0

    def decide(self, x, k: int, i: int | None = None) -> int:
        k = int(k)
        if i is None:
            i = self._next
        self._next = int(i) + int(np.shape(x)[-1])
        self.raw.append(k)
        if bool(quiet_windows(x)):
            return self._majority(None) if self.recent else k
        horizon = int(i) - round(HOLD_S * HOLD_RATE_HZ)
        self.recent = [(j, c) for j, c in self.recent if j > horizon] + [(int(i), k)]
        return self._majority(k)

    def _majority(self, tie: int | None) -> int:
        choices = [c for _, c in self.recent]
        votes = {c: choices.count(c) for c in choices}
        top = max(votes.values())
        if tie is not None and votes.get(tie) == top:
            return tie
        return next(c for c in reversed(choices) if votes[c] == top)


PRESETS = {
    "paper": {"n_platforms": 2, "channels": (64, 128, 256), "kernel": 7, "pool": 2, "center_horizontal_accel": True},
    "cpu": {"n_platforms": 2, "channels": (16, 32, 64), "kernel": 7, "pool": 2, "center_horizontal_accel": True},
}

registry.register(
    "classifier", PlatformClassifier, PRESETS, kind="classifier",
    description="X-IONet platform classifier: 3 x [Conv1d-BN-ReLU-MaxPool], average pool, linear logits",
    reference="X-IONet (RA-L 2026), section on platform classification",
)
