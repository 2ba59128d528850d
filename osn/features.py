"""Feature-Net (§3.2): 18 3x3 conv layers with ReLU and skip connections, 32-d output, shared by both views."""
from __future__ import annotations

import torch
from torch import nn


def conv(cin: int, cout: int, *, stride: int = 1, relu: bool = True) -> nn.Sequential:
    layers = [nn.Conv2d(cin, cout, 3, stride=stride, padding=1)]
    return nn.Sequential(*layers, nn.LeakyReLU(0.1, inplace=True)) if relu else nn.Sequential(*layers)


class ResidualBlock(nn.Module):
    def __init__(self, channels: int):
        super().__init__()
        # body.1.0 starts at zero (osn.network.init_weights): each block the identity (Goyal et al. 2017), so depth
        # does not multiply the features' scale at random initialization
        self.body = nn.Sequential(conv(channels, channels), conv(channels, channels, relu=False))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.relu(x + self.body(x))


class FeatureNet(nn.Module):
    """Two strided convs bring the image to 1/4 resolution (the paper is silent on where matching happens;
    GC-Net and PSMNet match at 1/4, which is what makes a 256x512 volume fit), then residual blocks; the
    last conv has no ReLU so features can take either sign. Layer count = 2 + 2 * blocks = `layers`.
    No normalization layer: with batch 1 and an online stream, BatchNorm statistics are those of one
    frame; each image is instead standardized per channel at the input, which also removes the global
    brightness and contrast changes of a new lighting condition. The output has unit RMS over its channels at
    every pixel: without it the residual sum grows without bound in the first online steps."""

    def __init__(self, *, features: int = 32, layers: int = 18, scale: int = 4):
        super().__init__()
        assert scale in (1, 2, 4), f"scale must be 1, 2 or 4, got {scale}"
        assert layers >= 4 and layers % 2 == 0, f"layers must be an even number >= 4, got {layers}"
        strides = {1: (1, 1), 2: (2, 1), 4: (2, 2)}[scale]
        self.stem = nn.Sequential(conv(3, features, stride=strides[0]), conv(features, features, stride=strides[1]))
        self.blocks = nn.Sequential(*[ResidualBlock(features) for _ in range((layers - 4) // 2)])
        self.head = nn.Sequential(conv(features, features), conv(features, features, relu=False))

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        # (B, 3, H, W) in [0, 1] -> (B, F, H/scale, W/scale)
        mean = image.mean(dim=(2, 3), keepdim=True)
        std = image.std(dim=(2, 3), keepdim=True).clamp_min(1e-3)
        x = self.stem((image - mean) / std)
        x = self.head(self.blocks(x) + x)
        return x * torch.rsqrt(x.pow(2).mean(1, keepdim=True) + 1e-6)   # unit RMS over channels at every pixel
