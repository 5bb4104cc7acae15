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

import torch
from torch import nn

from ..errors import ModelError
from . import registry
from .init import KAIMING_FAN_IN_RELU, init_weights_


class PlatformClassifier(nn.Module):
    """[B, 6, W] network-frame windows -> [B, n_platforms] logits (any W >= 2**len(channels))."""

    def __init__(self, n_platforms: int = 2, channels: Sequence[int] = (32, 64, 128), kernel: int = 7,
                 pool: int = 2, in_channels: int = 6, dropout: float = 0.0):
        super().__init__()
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
        return self.fc(self.drop(self.pool(self.features(x)).flatten(1)))


class Router(nn.Module):
    """Classifier + one expert per platform; each window goes to its argmax platform's expert.

    ``min_confidence``: windows whose softmax confidence is below it are still routed to the
    argmax expert (there is no better guess), but flagged: the output's ``"low_confidence"``
    [B] bool tensor is True for them, so a caller (the EKF pipeline) can inflate their
    covariance or skip their update. With ``min_confidence=0`` nothing is flagged.
    """

    def __init__(self, classifier: nn.Module, experts: dict[str, nn.Module], platforms: Sequence[str],
                 min_confidence: float = 0.0):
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


PRESETS = {
    "paper": {"n_platforms": 2, "channels": (64, 128, 256), "kernel": 7, "pool": 2},
    "cpu": {"n_platforms": 2, "channels": (16, 32, 64), "kernel": 7, "pool": 2},
}

registry.register(
    "classifier", PlatformClassifier, PRESETS, kind="classifier",
    description="X-IONet platform classifier: 3 x [Conv1d-BN-ReLU-MaxPool], average pool, linear logits",
    reference="X-IONet (RA-L 2026), section on platform classification",
)
