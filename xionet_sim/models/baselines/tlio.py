"""TLIO's network (Liu et al., "TLIO: Tight Learned Inertial Odometry", RA-L 2020).

Written for this project from the paper and ``CathIAS/TLIO`` ``src/network/model_resnet.py``, read
for the layout: the same 1-D ResNet-18 backbone as RoNIN (stem conv k7 s2 + max-pool, basic blocks
[2, 2, 2, 2], widths 64..512, kernel 3) and two identical FC blocks (1x1 conv to 128 + BN, FC
128*7 -> 512 -> 512 -> 3, ReLU, dropout 0.5), one for the displacement and one for the per-axis
log standard deviation. TLIO's output is already the 3-D displacement over the window, so nothing
changes there; we return ``log_var = 2 log_sigma`` and the diagonal covariance ``diag(exp(log_var))``.
The log-sigma is not clamped in the network (TLIO does not either); the shared output adds a smooth
variance floor of (1 cm)^2 (``models.normalize.VAR_FLOOR``) before losses and the EKF see it.
"""

from __future__ import annotations

from torch import nn

from ..registry import register
from .common import IN_CHANNELS, OUT_DIM, WINDOW, diagonal_output
from .ronin import FCHead, ResNet1DBackbone, init_resnet_


class TLIONet(nn.Module):
    """ResNet-18 1-D backbone with a displacement head and a log-sigma head."""

    def __init__(self, base_width: int = 64, blocks=(2, 2, 2, 2), kernel_size: int = 3, trans_planes: int = 128,
                 fc_dim: int = 512, dropout: float = 0.5, window: int = WINDOW, out_dim: int = OUT_DIM):
        super().__init__()
        self.backbone = ResNet1DBackbone(IN_CHANNELS, base_width, tuple(blocks), kernel_size, window)
        c, n = self.backbone.out_channels, self.backbone.out_length
        self.disp_head = FCHead(c, n, out_dim, trans_planes, fc_dim, dropout)
        self.log_sigma_head = FCHead(c, n, out_dim, trans_planes, fc_dim, dropout)
        init_resnet_(self)

    def forward(self, x):
        feat = self.backbone(x)
        return diagonal_output(self.disp_head(feat), 2.0 * self.log_sigma_head(feat))


TLIO_PRESETS = {
    "paper": {"base_width": 64, "blocks": (2, 2, 2, 2), "kernel_size": 3,
              "trans_planes": 128, "fc_dim": 512, "dropout": 0.5},
    "cpu": {"base_width": 16, "blocks": (1, 1, 1, 1), "kernel_size": 3,
            "trans_planes": 32, "fc_dim": 128, "dropout": 0.5},
}

register("tlio", TLIONet, TLIO_PRESETS, has_covariance=True,
         description="TLIO ResNet-18 1-D, displacement + diagonal log-sigma heads",
         reference="Liu et al., TLIO, RA-L 2020; CathIAS/TLIO src/network/model_resnet.py")
