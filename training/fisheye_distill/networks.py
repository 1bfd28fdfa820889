"""The student (ResNet18 encoder + Monodepth2-style depth decoder, 4 output scales) and the pose
network (ResNet18 on two stacked frames, axis-angle + translation), written from the published
architecture descriptions. Parameter names follow the torchvision / Monodepth2 state-dict keys,
as models/make_student.py names the ONNX initialisers.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

NUM_CH_ENC = [64, 64, 128, 256, 512]
NUM_CH_DEC = [16, 32, 64, 128, 256]
# Width multipliers a student may be built at: 1 is ResNet18 with Monodepth2's decoder (4.0 GMAC
# at 320x192); 0.5 halves every encoder and decoder channel count (1.0 GMAC), the light student.
WIDTHS = (1.0, 0.5)
NORM_MEAN = 0.45
NORM_STD = 0.225
SCALES = (0, 1, 2, 3)


class BasicBlock(nn.Module):
    def __init__(self, c_in: int, c_out: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(c_out)
        self.downsample = None
        if stride != 1 or c_in != c_out:
            self.downsample = nn.Sequential(
                nn.Conv2d(c_in, c_out, 1, stride, bias=False), nn.BatchNorm2d(c_out)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        shortcut = x if self.downsample is None else self.downsample(x)
        return F.relu(y + shortcut)


def channels(width: float) -> tuple[list[int], list[int]]:
    """(encoder, decoder) channel counts of a student at width multiplier `width`."""
    if width not in WIDTHS:
        raise ValueError(f"student width {width} not supported, expected one of {WIDTHS}")
    return ([int(c * width) for c in NUM_CH_ENC], [int(c * width) for c in NUM_CH_DEC])


class ResNet18(nn.Module):
    def __init__(self, in_channels: int = 3, width: float = 1.0) -> None:
        super().__init__()
        c = channels(width)[0]
        self.conv1 = nn.Conv2d(in_channels, c[0], 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(c[0])
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        self.layer1 = nn.Sequential(BasicBlock(c[0], c[1], 1), BasicBlock(c[1], c[1], 1))
        self.layer2 = nn.Sequential(BasicBlock(c[1], c[2], 2), BasicBlock(c[2], c[2], 1))
        self.layer3 = nn.Sequential(BasicBlock(c[2], c[3], 2), BasicBlock(c[3], c[3], 1))
        self.layer4 = nn.Sequential(BasicBlock(c[3], c[4], 2), BasicBlock(c[4], c[4], 1))
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
        # Zero-init of each residual branch's last BN gain (as torchvision offers): from scratch
        # every block starts as an identity, which trains deep nets stably without pretraining.
        for m in self.modules():
            if isinstance(m, BasicBlock):
                nn.init.zeros_(m.bn2.weight)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        features = [F.relu(self.bn1(self.conv1(x)))]
        y = self.maxpool(features[0])
        for layer in (self.layer1, self.layer2, self.layer3, self.layer4):
            y = layer(y)
            features.append(y)
        return features


class ResnetEncoder(nn.Module):
    """Monodepth2's wrapper: normalises (x - 0.45) / 0.225 and returns the 5 skip features."""

    def __init__(self, in_channels: int = 3, width: float = 1.0) -> None:
        super().__init__()
        self.encoder = ResNet18(in_channels, width)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        return self.encoder((x - NORM_MEAN) / NORM_STD)


class ConvBlock(nn.Module):
    """Reflection-padded 3x3 conv + ELU."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(c_in, c_out, 3)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.elu(self.conv(F.pad(x, (1, 1, 1, 1), mode="reflect")))


class Conv3x3(nn.Module):
    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(c_in, c_out, 3)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(F.pad(x, (1, 1, 1, 1), mode="reflect"))


class DepthDecoder(nn.Module):
    def __init__(self, width: float = 1.0) -> None:
        super().__init__()
        enc, dec = channels(width)
        convs = {}
        for i in range(4, -1, -1):
            c_in = enc[-1] if i == 4 else dec[i + 1]
            convs[f"upconv_{i}_0"] = ConvBlock(c_in, dec[i])
            c_in = dec[i] + (enc[i - 1] if i > 0 else 0)
            convs[f"upconv_{i}_1"] = ConvBlock(c_in, dec[i])
        for s in SCALES:
            convs[f"dispconv_{s}"] = Conv3x3(dec[s], 1)
        self.convs = nn.ModuleDict(convs)

    def forward(self, features: list[torch.Tensor]) -> dict[int, torch.Tensor]:
        """Sigmoid disparity per scale s, at 1/2^s of the input resolution."""
        out = {}
        y = features[-1]
        for i in range(4, -1, -1):
            y = self.convs[f"upconv_{i}_0"](y)
            y = F.interpolate(y, scale_factor=2, mode="nearest")
            if i > 0:
                y = torch.cat([y, features[i - 1]], dim=1)
            y = self.convs[f"upconv_{i}_1"](y)
            if i in SCALES:
                out[i] = torch.sigmoid(self.convs[f"dispconv_{i}"](y))
        return out


class DepthStudent(nn.Module):
    """Gray [B,1,H,W] or replicated [B,3,H,W] frames in [0,1] -> sigmoid disparity per scale.
    `width` scales every channel count (WIDTHS); the layer names stay the same."""

    def __init__(self, width: float = 1.0) -> None:
        super().__init__()
        self.width = width
        self.encoder = ResnetEncoder(3, width)
        self.decoder = DepthDecoder(width)

    def forward(self, image: torch.Tensor) -> dict[int, torch.Tensor]:
        if image.shape[1] == 1:
            image = image.expand(-1, 3, -1, -1)  # the runner's contract: gray replicated
        return self.decoder(self.encoder(image))


class PoseNet(nn.Module):
    """Two gray frames stacked as 2 channels (target, source) -> source_from_target as
    axis-angle [B,3] and translation [B,3]. It sees the distorted fisheye frames as they are."""

    def __init__(self) -> None:
        super().__init__()
        self.encoder = ResnetEncoder(2)
        self.squeeze = nn.Conv2d(NUM_CH_ENC[-1], 256, 1)
        self.pose0 = nn.Conv2d(256, 256, 3, 1, 1)
        self.pose1 = nn.Conv2d(256, 256, 3, 1, 1)
        self.pose2 = nn.Conv2d(256, 6, 1)

    def forward(self, target: torch.Tensor, source: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        y = self.encoder(torch.cat([target, source], dim=1))[-1]
        y = F.relu(self.squeeze(y))
        y = F.relu(self.pose0(y))
        y = F.relu(self.pose1(y))
        # Small outputs at the start (Monodepth2 scales by 0.01): frames are close in time.
        y = 0.01 * self.pose2(y).mean(dim=(2, 3))
        return y[:, :3], y[:, 3:]


def axis_angle_to_matrix(axis_angle: torch.Tensor, translation: torch.Tensor) -> torch.Tensor:
    """Rodrigues: [B,3] axis-angle and [B,3] translation -> [B,4,4]."""
    angle = torch.linalg.norm(axis_angle, dim=1, keepdim=True).clamp_min(1e-8)
    axis = axis_angle / angle
    x, y, z = axis.unbind(1)
    zeros = torch.zeros_like(x)
    skew = torch.stack([zeros, -z, y, z, zeros, -x, -y, x, zeros], dim=1).view(-1, 3, 3)
    s = torch.sin(angle).view(-1, 1, 1)
    c = torch.cos(angle).view(-1, 1, 1)
    eye = torch.eye(3, dtype=axis_angle.dtype, device=axis_angle.device).expand_as(skew)
    rotation = eye + s * skew + (1 - c) * (skew @ skew)
    transform = torch.zeros(axis_angle.shape[0], 4, 4, dtype=axis_angle.dtype,
                            device=axis_angle.device)
    transform[:, :3, :3] = rotation
    transform[:, :3, 3] = translation
    transform[:, 3, 3] = 1.0
    return transform


def freeze_batchnorm(module: nn.Module) -> None:
    """BatchNorm in eval mode with fixed affine parameters (the paper freezes BN): call after
    every `module.train()`."""
    for m in module.modules():
        if isinstance(m, nn.BatchNorm2d):
            m.eval()
            for p in m.parameters():
                p.requires_grad_(False)


MIN_DEPTH_M = 0.1
MAX_DEPTH_M = 100.0
DISP_A = 1.0 / MIN_DEPTH_M - 1.0 / MAX_DEPTH_M  # 9.99
DISP_B = 1.0 / MAX_DEPTH_M  # 0.01


def sigmoid_to_depth(sigmoid: torch.Tensor) -> torch.Tensor:
    """D = 1 / (a s + b), D in [0.1, 100] (the runner's contract)."""
    return 1.0 / (DISP_A * sigmoid + DISP_B)
