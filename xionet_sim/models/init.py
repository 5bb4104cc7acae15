"""Weight initialisation shared by the convolutional networks.

The peers differ only in which initialiser a convolution and a linear layer get (RoNIN/TLIO:
Kaiming fan-out convs and N(0, 0.01) linears; torchvision's mobile networks the same with
torch's default gain; the platform classifier Kaiming fan-in for both). BatchNorm starts as the
identity and biases at zero in all of them, so that part is written once here.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial

import torch
from torch import nn

Initialiser = Callable[[torch.Tensor], object]

KAIMING_FAN_OUT_RELU: Initialiser = partial(nn.init.kaiming_normal_, mode="fan_out", nonlinearity="relu")
"""RoNIN's and TLIO's convolutions."""
KAIMING_FAN_IN_RELU: Initialiser = partial(nn.init.kaiming_normal_, nonlinearity="relu")
NORMAL_0_01: Initialiser = partial(nn.init.normal_, mean=0.0, std=0.01)
"""RoNIN's, TLIO's and torchvision's mobile networks' linear layers."""


def init_weights_(module: nn.Module, conv: Initialiser, linear: Initialiser) -> None:
    """Every Conv1d weight by ``conv``, every Linear weight by ``linear``, their biases zero,
    every BatchNorm1d to the identity (weight 1, bias 0), in ``module.modules()`` order."""
    for m in module.modules():
        if isinstance(m, (nn.Conv1d, nn.Linear)):
            (conv if isinstance(m, nn.Conv1d) else linear)(m.weight)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.BatchNorm1d):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)
