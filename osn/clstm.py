"""Convolutional LSTM (Shi et al. 2015, §3.5), in 2D (after the Feature-Net) and 3D (Match-Net bottleneck)."""
from __future__ import annotations

import torch
from torch import nn


class ConvLSTMCell(nn.Module):
    """One cLSTM cell whose state lives inside the module: `forward(x)` reads and updates it.

    The state is detached after each update (truncated backprop through time of one frame: the online loop
    takes one step per frame), carried from frame to frame, and cleared by `reset()` or a change of shape.
    """

    def __init__(self, channels: int, *, kernel: int = 3, dims: int = 2):
        super().__init__()
        Conv = nn.Conv2d if dims == 2 else nn.Conv3d
        self.gates = Conv(2 * channels, 4 * channels, kernel, padding=kernel // 2)
        with torch.no_grad():  # forget gate biased open: memory is kept unless the input says otherwise
            self.gates.bias.zero_()
            self.gates.bias[channels:2 * channels].fill_(1.0)   # kept by osn.network.init_weights
        self.state: tuple[torch.Tensor, torch.Tensor] | None = None

    def reset(self) -> None:
        self.state = None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.state is None or self.state[0].shape != x.shape:
            self.state = (torch.zeros_like(x), torch.zeros_like(x))
        h, c = self.state
        i, f, o, g = self.gates(torch.cat([x, h], dim=1)).chunk(4, dim=1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        self.state = (h.detach(), c.detach())
        return h


class ConvBlock(nn.Module):
    """What replaces a cLSTM in the "without LSTMs" ablation: a conv of the same kernel and width, no state."""

    def __init__(self, channels: int, *, kernel: int = 3, dims: int = 2):
        super().__init__()
        Conv = nn.Conv2d if dims == 2 else nn.Conv3d
        self.conv = Conv(channels, channels, kernel, padding=kernel // 2)
        self.state = None

    def reset(self) -> None:
        pass

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.conv(x))


def recurrent(channels: int, *, lstm: bool, kernel: int, dims: int) -> nn.Module:
    return (ConvLSTMCell if lstm else ConvBlock)(channels, kernel=kernel, dims=dims)
