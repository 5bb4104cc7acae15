"""RoNIN's three networks (Herath, Yan, Furukawa, ICRA 2020): ResNet, LSTM and TCN.

Written for this project from the paper and the public code, which was read for the layer sizes:
``Sachini/ronin`` ``source/model_resnet1d.py`` and ``source/ronin_resnet.py`` (ResNet-18 1-D and its
FC head), ``source/model_temporal.py`` and ``source/ronin_lstm_tcn.py`` (LSTM and TCN sequence
models), and ``source/tcn.py`` (the locuslab temporal block with PReLU that RoNIN modified).

Departures from the published models (all because the project predicts 3-D displacement):
- ResNet: RoNIN regresses the window's mean 2-D velocity; ours outputs 3 numbers, the 3-D
  displacement over the 1 s window (= mean velocity x 1 s). The layers are unchanged.
- LSTM and TCN: RoNIN trains them on 400-sample sequences with a per-frame 2-D velocity and a loss
  on cumulative sums. Ours consumes the project's 200-sample window, keeps the per-frame velocity
  output (now 3-D) and returns the window displacement as mean(per-frame velocity) x 1 s, so the
  same loss and EKF code serve every model.
"""

from __future__ import annotations

from torch import nn
from torch.nn.utils.parametrizations import weight_norm

from ..init import KAIMING_FAN_OUT_RELU, NORMAL_0_01, init_weights_
from ..registry import register
from .common import IN_CHANNELS, OUT_DIM, WINDOW, conv_out_len, velocity_to_displacement

# ---------------------------------------------------------------------------------------------
# ResNet-18 1-D (also TLIO's backbone)
# ---------------------------------------------------------------------------------------------

STEM_KERNEL, STEM_STRIDE, STEM_PAD = 7, 2, 3
POOL_KERNEL, POOL_STRIDE, POOL_PAD = 3, 2, 1


class BasicBlock1D(nn.Module):
    """conv-BN-ReLU-conv-BN plus identity (or strided 1x1 conv + BN) shortcut, then ReLU."""

    def __init__(self, in_ch: int, out_ch: int, kernel_size: int = 3, stride: int = 1):
        super().__init__()
        pad = kernel_size // 2
        self.body = nn.Sequential(
            nn.Conv1d(in_ch, out_ch, kernel_size, stride, pad, bias=False), nn.BatchNorm1d(out_ch),
            nn.ReLU(inplace=True),
            nn.Conv1d(out_ch, out_ch, kernel_size, 1, pad, bias=False), nn.BatchNorm1d(out_ch))
        self.shortcut = (nn.Identity() if stride == 1 and in_ch == out_ch else nn.Sequential(
            nn.Conv1d(in_ch, out_ch, 1, stride, bias=False), nn.BatchNorm1d(out_ch)))
        self.act = nn.ReLU(inplace=True)

    def forward(self, x):
        return self.act(self.body(x) + self.shortcut(x))


class ResNet1DBackbone(nn.Module):
    """Stem (conv k7 s2 -> BN -> ReLU -> max-pool k3 s2) and four residual groups.

    Group widths are ``base_width * 2**i``; the first group keeps the length, the others halve it.
    For a 200-sample window: 200 -> 100 (stem conv) -> 50 (pool) -> 50 -> 25 -> 13 -> 7, which is
    where RoNIN's ``in_dim = 7`` in its FC head comes from.
    """

    def __init__(self, in_channels: int = IN_CHANNELS, base_width: int = 64, blocks=(2, 2, 2, 2),
                 kernel_size: int = 3, window: int = WINDOW):
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv1d(in_channels, base_width, STEM_KERNEL, STEM_STRIDE, STEM_PAD, bias=False),
            nn.BatchNorm1d(base_width), nn.ReLU(inplace=True),
            nn.MaxPool1d(POOL_KERNEL, POOL_STRIDE, POOL_PAD))
        length = conv_out_len(conv_out_len(window, STEM_KERNEL, STEM_STRIDE, STEM_PAD),
                              POOL_KERNEL, POOL_STRIDE, POOL_PAD)
        groups, ch = [], base_width
        for i, n in enumerate(blocks):
            out_ch, stride = base_width * 2 ** i, (1 if i == 0 else 2)
            layers = [BasicBlock1D(ch, out_ch, kernel_size, stride)]
            layers += [BasicBlock1D(out_ch, out_ch, kernel_size) for _ in range(1, n)]
            groups.append(nn.Sequential(*layers))
            length = conv_out_len(length, kernel_size, stride, kernel_size // 2)
            ch = out_ch
        self.groups = nn.Sequential(*groups)
        self.out_channels, self.out_length = ch, length

    def forward(self, x):
        return self.groups(self.stem(x))


class FCHead(nn.Module):
    """RoNIN/TLIO output block: 1x1 conv to ``trans_planes`` + BN, flatten, FC-ReLU-drop x2, FC."""

    def __init__(self, in_ch: int, length: int, out_dim: int, trans_planes: int = 128, fc_dim: int = 512,
                 dropout: float = 0.5):
        super().__init__()
        self.transition = nn.Sequential(nn.Conv1d(in_ch, trans_planes, 1, bias=False), nn.BatchNorm1d(trans_planes))
        self.fc = nn.Sequential(
            nn.Flatten(), nn.Linear(trans_planes * length, fc_dim), nn.ReLU(inplace=True), nn.Dropout(dropout),
            nn.Linear(fc_dim, fc_dim), nn.ReLU(inplace=True), nn.Dropout(dropout), nn.Linear(fc_dim, out_dim))

    def forward(self, x):
        return self.fc(self.transition(x))


def init_resnet_(module: nn.Module) -> None:
    """RoNIN/TLIO initialisation: Kaiming-normal (fan-out) convs, unit BN, N(0, 0.01) linear layers."""
    init_weights_(module, conv=KAIMING_FAN_OUT_RELU, linear=NORMAL_0_01)


class RoninResNet(nn.Module):
    """RoNIN ResNet: 1-D ResNet-18 + FC head; outputs the window's 3-D displacement."""

    def __init__(self, base_width: int = 64, blocks=(2, 2, 2, 2), kernel_size: int = 3, trans_planes: int = 128,
                 fc_dim: int = 512, dropout: float = 0.5, window: int = WINDOW, out_dim: int = OUT_DIM):
        super().__init__()
        self.backbone = ResNet1DBackbone(IN_CHANNELS, base_width, tuple(blocks), kernel_size, window)
        self.head = FCHead(self.backbone.out_channels, self.backbone.out_length, out_dim, trans_planes, fc_dim,
                           dropout)
        init_resnet_(self)

    def forward(self, x):
        return {"disp": self.head(self.backbone(x))}


# ---------------------------------------------------------------------------------------------
# LSTM
# ---------------------------------------------------------------------------------------------

class RoninLSTM(nn.Module):
    """RoNIN's simple LSTM: stacked LSTM, then two linear layers (hidden -> ``head_dim`` -> 3) per frame.

    RoNIN's hidden linear width is 5 x its output size (10 for 2-D velocity); ``head_dim`` keeps 10.
    The per-frame velocities are averaged into the window displacement.
    """

    def __init__(self, hidden: int = 100, layers: int = 3, head_dim: int = 10, dropout: float = 0.0,
                 out_dim: int = OUT_DIM):
        super().__init__()
        self.lstm = nn.LSTM(IN_CHANNELS, hidden, layers, batch_first=True, dropout=dropout if layers > 1 else 0.0)
        self.linear1 = nn.Linear(hidden, head_dim)
        self.linear2 = nn.Linear(head_dim, out_dim)

    def forward(self, x):
        h, _ = self.lstm(x.transpose(1, 2))
        vel = self.linear2(self.linear1(h))
        return {"disp": velocity_to_displacement(vel)}


# ---------------------------------------------------------------------------------------------
# TCN
# ---------------------------------------------------------------------------------------------

TCN_PUBLISHED_RECEPTIVE_FIELD = 253
"""RoNIN's TCN (kernel 3, six levels with dilations 1..32) sees 253 samples."""


def tcn_receptive_field(kernel_size: int, levels: int) -> int:
    """Samples seen by the last output: each level has two causal convs with dilation 2**i.

    1 + sum_i 2 (k - 1) 2**i = 1 + 2 (k - 1)(2**levels - 1).
    """
    return 1 + 2 * (kernel_size - 1) * (2 ** levels - 1)


class CausalConv1d(nn.Module):
    """Weight-normalised dilated convolution padded on the left only, so output t sees inputs <= t."""

    def __init__(self, in_ch: int, out_ch: int, kernel_size: int, dilation: int):
        super().__init__()
        conv = nn.Conv1d(in_ch, out_ch, kernel_size, dilation=dilation)
        nn.init.normal_(conv.weight, 0.0, 0.01)   # locuslab/RoNIN init, applied before the re-parametrisation
        self.conv = weight_norm(conv)
        self.left_pad = (kernel_size - 1) * dilation

    def forward(self, x):
        return self.conv(nn.functional.pad(x, (self.left_pad, 0)))


class TemporalBlock(nn.Module):
    """Two causal convs (PReLU, dropout) with a residual (1x1 conv when widths differ), then PReLU."""

    def __init__(self, in_ch: int, out_ch: int, kernel_size: int, dilation: int, dropout: float):
        super().__init__()
        self.net = nn.Sequential(
            CausalConv1d(in_ch, out_ch, kernel_size, dilation), nn.PReLU(), nn.Dropout(dropout),
            CausalConv1d(out_ch, out_ch, kernel_size, dilation), nn.PReLU(), nn.Dropout(dropout))
        self.shortcut = nn.Identity() if in_ch == out_ch else nn.Conv1d(in_ch, out_ch, 1)
        if isinstance(self.shortcut, nn.Conv1d):
            nn.init.normal_(self.shortcut.weight, 0.0, 0.01)
        self.act = nn.PReLU()

    def forward(self, x):
        return self.act(self.net(x) + self.shortcut(x))


class RoninTCN(nn.Module):
    """RoNIN TCN: temporal blocks with dilations 1, 2, 4, ..., dropout, 1x1 conv to per-frame velocity."""

    def __init__(self, channels=(32, 64, 128, 256, 72, 36), kernel_size: int = 3, dropout: float = 0.2,
                 out_dim: int = OUT_DIM):
        super().__init__()
        blocks, ch = [], IN_CHANNELS
        for i, out_ch in enumerate(channels):
            blocks.append(TemporalBlock(ch, out_ch, kernel_size, 2 ** i, dropout))
            ch = out_ch
        self.tcn = nn.Sequential(*blocks)
        self.dropout = nn.Dropout(dropout)
        self.output = nn.Conv1d(ch, out_dim, 1)
        nn.init.normal_(self.output.weight, 0.0, 0.01)
        nn.init.normal_(self.output.bias, 0.0, 0.001)
        self.receptive_field = tcn_receptive_field(kernel_size, len(channels))

    def forward(self, x):
        vel = self.output(self.dropout(self.tcn(x)))          # [B, 3, T]
        return {"disp": velocity_to_displacement(vel.transpose(1, 2))}


# ---------------------------------------------------------------------------------------------
# Registration
# ---------------------------------------------------------------------------------------------

RESNET_PRESETS = {
    "paper": {"base_width": 64, "blocks": (2, 2, 2, 2), "kernel_size": 3,
              "trans_planes": 128, "fc_dim": 512, "dropout": 0.5},
    "cpu": {"base_width": 16, "blocks": (1, 1, 1, 1), "kernel_size": 3,
            "trans_planes": 32, "fc_dim": 128, "dropout": 0.5},
}
LSTM_PRESETS = {
    "paper": {"hidden": 100, "layers": 3, "head_dim": 10},
    "cpu": {"hidden": 32, "layers": 2, "head_dim": 10},
}
TCN_PRESETS = {
    "paper": {"channels": (32, 64, 128, 256, 72, 36), "kernel_size": 3, "dropout": 0.2},
    # six levels kept so the receptive field stays the published 253 samples
    "cpu": {"channels": (16, 16, 32, 32, 24, 16), "kernel_size": 3, "dropout": 0.2},
}

register("ronin_resnet", RoninResNet, RESNET_PRESETS,
         description="RoNIN ResNet-18 1-D + FC head; 3-D window displacement (published: mean 2-D velocity)",
         reference="Herath et al., RoNIN, ICRA 2020; Sachini/ronin source/model_resnet1d.py")
register("ronin_lstm", RoninLSTM, LSTM_PRESETS,
         description="RoNIN LSTM (3x100); per-frame 3-D velocity averaged into the window displacement",
         reference="Herath et al., RoNIN, ICRA 2020; Sachini/ronin source/model_temporal.py")
register("ronin_tcn", RoninTCN, TCN_PRESETS,
         description="RoNIN TCN (k3, 6 levels, receptive field 253); per-frame velocity -> window displacement",
         reference="Herath et al., RoNIN, ICRA 2020; Sachini/ronin source/model_temporal.py, source/tcn.py")
