"""Match-Net (§3.4): a 3D-conv encoder-decoder over the feature volume, a cLSTM at its bottleneck, and a
projection to a cost volume (one channel per disparity) that soft-argmin turns into disparity."""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .clstm import recurrent
from .volume import group_correlation, volume_conv


def after_conv(c: int, norm: bool) -> list[nn.Module]:
    """What follows each 3D conv but the projection: with norm, an instance norm (each channel to zero mean and unit
    variance over the volume (D, H, W), then a learnt scale and shift); then the leaky ReLU."""
    return ([nn.InstanceNorm3d(c, affine=True)] if norm else []) + [nn.LeakyReLU(0.1, inplace=True)]


def conv3d(cin: int, cout: int, *, stride: int = 1, norm: bool = False) -> nn.Sequential:
    return nn.Sequential(nn.Conv3d(cin, cout, 3, stride=stride, padding=1), *after_conv(cout, norm))


def up3d(cin: int, cout: int, *, norm: bool = False) -> nn.Sequential:
    return nn.Sequential(nn.ConvTranspose3d(cin, cout, 4, stride=2, padding=1), *after_conv(cout, norm))


class MatchNet(nn.Module):
    """Hourglass of depth 2 (paper silent; GC-Net uses 4 on a much larger budget): full, 1/2 and 1/4 of the
    volume's (D+1, H, W), with skips between encoder and decoder at equal resolution, widths c, 2c, 4c. With
    `correlation` groups, the first layer also convolves the two views' group-wise correlation (GwcNet)."""

    def __init__(self, *, features: int = 32, channels: int = 16, lstm: bool = True, lstm_kernel: int = 3,
                 norm: bool = False, correlation: int = 0):
        super().__init__()
        c = channels
        self.first = nn.Conv3d(2 * features, c, 3, padding=1)   # applied to the feature volume by volume_conv
        self.correlate = nn.Conv3d(correlation, c, 3, padding=1, bias=False) if correlation else None
        self.first_act = nn.Sequential(*after_conv(c, norm))
        self.enc0 = conv3d(c, c, norm=norm)
        self.enc1 = nn.Sequential(conv3d(c, 2 * c, stride=2, norm=norm), conv3d(2 * c, 2 * c, norm=norm))
        self.enc2 = nn.Sequential(conv3d(2 * c, 4 * c, stride=2, norm=norm), conv3d(4 * c, 4 * c, norm=norm))
        self.lstm = recurrent(4 * c, lstm=lstm, kernel=lstm_kernel, dims=3)
        self.dec1 = up3d(4 * c, 2 * c, norm=norm)
        self.dec0 = up3d(2 * c, c, norm=norm)
        self.project = nn.Conv3d(c, 1, 3, padding=1)

    def forward(self, reference: torch.Tensor, other: torch.Tensor, levels: int, *, fused: bool = True) -> torch.Tensor:
        # (B, F, H, W) x2 -> cost (B, levels, H, W) of the volume feature_volume(reference, other, levels)
        assert all(s % 4 == 0 for s in reference.shape[2:]), f"H, W must be multiples of 4, got {reference.shape}"
        x0 = volume_conv(reference, other, levels, self.first, fused=fused)
        if self.correlate is not None:
            x0 = x0 + self.correlate(group_correlation(reference, other, levels, self.correlate.in_channels))
        x0 = self.first_act(x0)
        x0 = self.enc0(x0.contiguous(memory_format=torch.channels_last_3d) if fused else x0)
        x1 = self.enc1(x0)
        x2 = self.lstm(self.enc2(x1))                            # bottleneck cLSTM, (B, 4c, ~D/4, H/4, W/4)
        y1 = crop_to(self.dec1(x2), x1) + x1
        y0 = crop_to(self.dec0(y1), x0) + x0
        return self.project(y0).squeeze(1)


def crop_to(x: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """Pad or crop the disparity axis of a decoder output to the skip's (D+1 need not be a multiple of 4)."""
    extra = like.shape[2] - x.shape[2]
    return F.pad(x, (0, 0, 0, 0, 0, extra)) if extra > 0 else x[:, :, : like.shape[2]]
