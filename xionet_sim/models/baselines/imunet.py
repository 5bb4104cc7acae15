"""IMUNet and the mobile networks it was compared with, as 1-D networks on [B, 6, 200] windows.

IMUNet (Zeinali, Zanddizari, Chen, "IMUNet: Efficient Regression Architecture for Inertial IMU
Navigation and Positioning", IEEE TIM 2024) and its 1-D adaptations of MobileNetV1, MnasNet and
EfficientNet-B0 were trained in RoNIN's pipeline. Written for this project from the papers and from
``BehnamZeinali/IMUNet`` ``RONIN_torch/IMUNet.py``, ``MobileNet.py``, ``MnasNet.py`` and
``EfficientnetB0.py``, read for the layouts:

- ``imunet``: RoNIN's stem (conv k7 s2 + max-pool), then depthwise-separable blocks (dw k3 -> BN ->
  ELU -> pw 1x1 -> BN -> ELU, residual add, ELU) in pairs widening 64 -> 1024, a k2 conv to 400
  channels + BN, flatten, ELU, one linear layer. One public revision also subtracts a learnt
  multiple of the flattened input before the last layer; that is left out here.
- ``mobilenet``: MobileNetV1 (Howard et al. 2017) in 1-D: conv k3 s2 -> 13 depthwise-separable
  blocks (ReLU, no residual) 32 -> 1024, global average pool, linear.
- ``mnasnet``: MnasNet-A1 (Tan et al. 2019, Fig. 7) in 1-D: inverted residuals (MBConv) with
  squeeze-and-excitation in the stages the paper marks, ReLU, conv 1x1 to 1280, pool, linear.
  IMUNet's repository adapts the SE-free B1 table instead; ``se_ratio=0`` removes the SE gates.
- ``efficientnet``: EfficientNet-B0 (Tan & Le 2019, Table 1) in 1-D: MBConv with SE (ratio 0.25 of
  the block input), swish, conv 1x1 to 1280, pool, dropout 0.2, linear. Stochastic depth is omitted.
  IMUNet's repository also omits SE.

Every network outputs the 3-D displacement over the window (the published ones regress RoNIN's
mean 2-D velocity); none has a covariance head.
"""

from __future__ import annotations

import math
from functools import partial

from torch import nn

from ..init import NORMAL_0_01, init_weights_
from ..registry import register
from .common import IN_CHANNELS, OUT_DIM, WINDOW, conv_out_len


def _make_divisible(c: float, divisor: int = 8) -> int:
    """Round a scaled width to a multiple of ``divisor`` without going 10 % below it (MobileNet rule)."""
    out = max(divisor, int(c + divisor / 2) // divisor * divisor)
    return out + divisor if out < 0.9 * c else out


_KAIMING_FAN_OUT = partial(nn.init.kaiming_normal_, mode="fan_out")
"""torchvision's mobile networks' convolutions (torch's default gain, sqrt(2) as ReLU's)."""


def _init_mobile_(module: nn.Module) -> None:
    """Kaiming-normal convs, unit BN, N(0, 0.01) linear (torchvision's mobile-network initialisation)."""
    init_weights_(module, conv=_KAIMING_FAN_OUT, linear=NORMAL_0_01)


def conv_bn_act(in_ch: int, out_ch: int, kernel: int, stride: int = 1, groups: int = 1,
                act: type[nn.Module] | None = nn.ReLU) -> nn.Sequential:
    layers = [nn.Conv1d(in_ch, out_ch, kernel, stride, kernel // 2, groups=groups, bias=False), nn.BatchNorm1d(out_ch)]
    if act is not None:
        layers.append(act())
    return nn.Sequential(*layers)


# ---------------------------------------------------------------------------------------------
# IMUNet
# ---------------------------------------------------------------------------------------------

class DSResidualBlock(nn.Module):
    """IMUNet block: depthwise k3 -> BN -> ELU -> pointwise -> BN -> ELU, plus shortcut, then ELU."""

    def __init__(self, in_ch: int, out_ch: int, stride: int = 1, project: bool = False):
        super().__init__()
        self.body = nn.Sequential(conv_bn_act(in_ch, in_ch, 3, stride, groups=in_ch, act=nn.ELU),
                                  conv_bn_act(in_ch, out_ch, 1, act=nn.ELU))
        if not project and (stride != 1 or in_ch != out_ch):
            raise ValueError("an identity shortcut needs stride 1 and equal widths")
        self.shortcut = (nn.Sequential(nn.Conv1d(in_ch, out_ch, 1, stride, bias=False), nn.BatchNorm1d(out_ch))
                         if project else nn.Identity())
        self.act = nn.ELU()

    def forward(self, x):
        return self.act(self.body(x) + self.shortcut(x))


class IMUNet(nn.Module):
    """IMUNet: RoNIN stem, six pairs of depthwise-separable residual blocks, k2 conv head, linear out.

    ``widths`` are the six stage widths; the first stage keeps the stem width and has identity
    shortcuts, every later stage starts with a projected shortcut (and halves the length from the
    third stage on), as in the public code. 200 samples -> 100 -> 50 -> 50 -> 50 -> 25 -> 13 -> 7 -> 4,
    then the k2 head conv -> 3, so the linear layer sees 400 x 3 = 1200 features.
    """

    def __init__(self, widths=(64, 64, 128, 256, 512, 1024), head_channels: int = 400, window: int = WINDOW,
                 out_dim: int = OUT_DIM):
        super().__init__()
        w = list(widths)
        self.stem = nn.Sequential(nn.Conv1d(IN_CHANNELS, w[0], 7, 2, 3, bias=False), nn.BatchNorm1d(w[0]),
                                  nn.ReLU(inplace=True), nn.MaxPool1d(3, 2, 1))
        length = conv_out_len(conv_out_len(window, 7, 2, 3), 3, 2, 1)
        blocks, ch = [DSResidualBlock(w[0], w[0]), DSResidualBlock(w[0], w[0])], w[0]
        for i, out_ch in enumerate(w[1:], start=1):
            stride = 1 if i == 1 else 2
            blocks += [DSResidualBlock(ch, out_ch, stride, project=True), DSResidualBlock(out_ch, out_ch)]
            length, ch = conv_out_len(length, 3, stride, 1), out_ch
        self.blocks = nn.Sequential(*blocks)
        self.head_conv = nn.Sequential(nn.Conv1d(ch, head_channels, 2), nn.BatchNorm1d(head_channels))
        self.flat_features = head_channels * conv_out_len(length, 2)
        self.fc = nn.Sequential(nn.Flatten(), nn.ELU(), nn.Linear(self.flat_features, out_dim))
        _init_mobile_(self)

    def forward(self, x):
        return {"disp": self.fc(self.head_conv(self.blocks(self.stem(x))))}


# ---------------------------------------------------------------------------------------------
# MobileNetV1
# ---------------------------------------------------------------------------------------------

MOBILENET_V1_LAYOUT = ((64, 1), (128, 2), (128, 1), (256, 2), (256, 1), (512, 2),
                       (512, 1), (512, 1), (512, 1), (512, 1), (512, 1), (1024, 2), (1024, 1))
"""(width, stride) of MobileNetV1's 13 depthwise-separable blocks after the 32-wide stem."""


class MobileNet1D(nn.Module):
    """MobileNetV1 in 1-D with a width multiplier; ``depth`` keeps the first N of the 13 blocks."""

    def __init__(self, width_mult: float = 1.0, stem_width: int = 32, depth: int = len(MOBILENET_V1_LAYOUT),
                 dropout: float = 0.0, out_dim: int = OUT_DIM):
        super().__init__()
        ch = _make_divisible(stem_width * width_mult)
        layers = [conv_bn_act(IN_CHANNELS, ch, 3, 2)]
        for width, stride in MOBILENET_V1_LAYOUT[:depth]:
            out_ch = _make_divisible(width * width_mult)
            layers += [conv_bn_act(ch, ch, 3, stride, groups=ch), conv_bn_act(ch, out_ch, 1)]
            ch = out_ch
        self.features = nn.Sequential(*layers)
        self.head = nn.Sequential(nn.AdaptiveAvgPool1d(1), nn.Flatten(), nn.Dropout(dropout), nn.Linear(ch, out_dim))
        _init_mobile_(self)

    def forward(self, x):
        return {"disp": self.head(self.features(x))}


# ---------------------------------------------------------------------------------------------
# MBConv (MnasNet, EfficientNet)
# ---------------------------------------------------------------------------------------------

class SqueezeExcite1D(nn.Module):
    """Channel gate: global average pool -> 1x1 reduce -> act -> 1x1 expand -> sigmoid -> scale."""

    def __init__(self, channels: int, squeeze: int, act: type[nn.Module]):
        super().__init__()
        self.gate = nn.Sequential(nn.AdaptiveAvgPool1d(1), nn.Conv1d(channels, squeeze, 1), act(),
                                  nn.Conv1d(squeeze, channels, 1), nn.Sigmoid())

    def forward(self, x):
        return x * self.gate(x)


class MBConv1D(nn.Module):
    """Inverted residual: 1x1 expand (if t > 1) -> depthwise k -> [SE] -> 1x1 project (linear)."""

    def __init__(self, in_ch: int, out_ch: int, expand: int, kernel: int, stride: int, se_ratio: float,
                 act: type[nn.Module]):
        super().__init__()
        mid = in_ch * expand
        layers = [conv_bn_act(in_ch, mid, 1, act=act)] if expand != 1 else []
        layers.append(conv_bn_act(mid, mid, kernel, stride, groups=mid, act=act))
        if se_ratio > 0:
            layers.append(SqueezeExcite1D(mid, max(1, int(in_ch * se_ratio)), act))
        layers.append(conv_bn_act(mid, out_ch, 1, act=None))
        self.body = nn.Sequential(*layers)
        self.residual = stride == 1 and in_ch == out_ch

    def forward(self, x):
        y = self.body(x)
        return x + y if self.residual else y


class MBConvNet1D(nn.Module):
    """Stem conv k3 s2 -> [first block] -> MBConv stages -> conv 1x1 head -> pool -> dropout -> linear.

    ``stages`` rows are (expand t, width c, repeats n, stride s, kernel k, use_se); widths scale by
    ``width_mult`` and repeats by ``depth_mult`` (rounded up), as in EfficientNet's compound scaling;
    the head width is given explicitly.
    ``sep_first`` inserts MnasNet's SepConv (dw k3 -> pw to ``first_width``, linear) after the stem.
    """

    def __init__(self, stages, stem_width: int = 32, first_width: int | None = None, head_width: int = 1280,
                 width_mult: float = 1.0, depth_mult: float = 1.0, se_ratio: float = 0.25, dropout: float = 0.2,
                 act: type[nn.Module] = nn.ReLU, out_dim: int = OUT_DIM):
        super().__init__()
        ch = _make_divisible(stem_width * width_mult)
        layers = [conv_bn_act(IN_CHANNELS, ch, 3, 2, act=act)]
        if first_width is not None:
            out_ch = _make_divisible(first_width * width_mult)
            layers += [conv_bn_act(ch, ch, 3, groups=ch, act=act), conv_bn_act(ch, out_ch, 1, act=None)]
            ch = out_ch
        for t, c, n, s, k, use_se in stages:
            out_ch = _make_divisible(c * width_mult)
            for i in range(math.ceil(n * depth_mult)):
                layers.append(MBConv1D(ch, out_ch, t, k, s if i == 0 else 1, se_ratio if use_se else 0.0, act))
                ch = out_ch
        layers.append(conv_bn_act(ch, head_width, 1, act=act))
        self.features = nn.Sequential(*layers)
        self.head = nn.Sequential(nn.AdaptiveAvgPool1d(1), nn.Flatten(), nn.Dropout(dropout),
                                  nn.Linear(head_width, out_dim))
        _init_mobile_(self)

    def forward(self, x):
        return {"disp": self.head(self.features(x))}


MNASNET_A1_STAGES = (
    # t, c, n, s, k, SE
    (6, 24, 2, 2, 3, False),
    (3, 40, 3, 2, 5, True),
    (6, 80, 4, 2, 3, False),
    (6, 112, 2, 1, 3, True),
    (6, 160, 3, 2, 5, True),
    (6, 320, 1, 1, 3, False),
)
"""MnasNet-A1 after the stem (conv 3x3 s2, 32) and SepConv (16), from the paper's Fig. 7(a)."""

EFFICIENTNET_B0_STAGES = (
    (1, 16, 1, 1, 3, True),
    (6, 24, 2, 2, 3, True),
    (6, 40, 2, 2, 5, True),
    (6, 80, 3, 2, 3, True),
    (6, 112, 3, 1, 5, True),
    (6, 192, 4, 2, 5, True),
    (6, 320, 1, 1, 3, True),
)
"""EfficientNet-B0 stages 2-8 of the paper's Table 1 (stage 1 is the stem conv 3x3 s2, 32)."""


def mnasnet(width_mult: float = 1.0, depth_mult: float = 1.0, head_width: int = 1280, se_ratio: float = 0.25,
            dropout: float = 0.2, out_dim: int = OUT_DIM) -> MBConvNet1D:
    """MnasNet-A1 in 1-D (ReLU activations, SE with sigmoid gate)."""
    return MBConvNet1D(MNASNET_A1_STAGES, 32, 16, head_width, width_mult, depth_mult, se_ratio, dropout, nn.ReLU,
                       out_dim)


def efficientnet(width_mult: float = 1.0, depth_mult: float = 1.0, head_width: int = 1280, se_ratio: float = 0.25,
                 dropout: float = 0.2, out_dim: int = OUT_DIM) -> MBConvNet1D:
    """EfficientNet-B0 in 1-D (swish = SiLU activations, SE on every MBConv)."""
    return MBConvNet1D(EFFICIENTNET_B0_STAGES, 32, None, head_width, width_mult, depth_mult, se_ratio, dropout,
                       nn.SiLU, out_dim)


# ---------------------------------------------------------------------------------------------
# Registration
# ---------------------------------------------------------------------------------------------

IMUNET_PRESETS = {
    "paper": {"widths": (64, 64, 128, 256, 512, 1024), "head_channels": 400},
    "cpu": {"widths": (16, 16, 32, 48, 64, 96), "head_channels": 48},
}
MOBILENET_PRESETS = {
    "paper": {"width_mult": 1.0},
    "cpu": {"width_mult": 0.25, "depth": 9},
}
MNASNET_PRESETS = {
    "paper": {"width_mult": 1.0, "depth_mult": 1.0, "head_width": 1280},
    "cpu": {"width_mult": 0.35, "depth_mult": 0.5, "head_width": 128},
}
EFFICIENTNET_PRESETS = {
    "paper": {"width_mult": 1.0, "depth_mult": 1.0, "head_width": 1280},
    "cpu": {"width_mult": 0.35, "depth_mult": 0.5, "head_width": 128},
}

_IMUNET_REF = "Zeinali et al., IMUNet, IEEE TIM 2024; BehnamZeinali/IMUNet RONIN_torch/"
register("imunet", IMUNet, IMUNET_PRESETS,
         description="IMUNet: depthwise-separable residual 1-D CNN (ELU), k2 conv to 400 ch, flatten, linear",
         reference=_IMUNET_REF + "IMUNet.py")
register("mobilenet", MobileNet1D, MOBILENET_PRESETS,
         description="MobileNetV1 in 1-D (depthwise-separable, ReLU), global pool, linear",
         reference="Howard et al. 2017; " + _IMUNET_REF + "MobileNet.py")
register("mnasnet", mnasnet, MNASNET_PRESETS,
         description="MnasNet-A1 in 1-D: MBConv inverted residuals with SE, ReLU",
         reference="Tan et al., CVPR 2019; " + _IMUNET_REF + "MnasNet.py")
register("efficientnet", efficientnet, EFFICIENTNET_PRESETS,
         description="EfficientNet-B0 in 1-D: MBConv + SE, swish",
         reference="Tan & Le, ICML 2019; " + _IMUNET_REF + "EfficientnetB0.py")
