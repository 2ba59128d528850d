"""The cost volume from 1/s resolution to the input's: RAFT's convex upsampler, guided by the warping error (one of
osn's additions; the paper's method upsamples bilinearly, osn.network)."""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .volume import soft_argmin
from .warp import warp


def bilinear_logits(s: int) -> torch.Tensor:
    """(9 * s * s,) logits whose softmax over the 3x3 neighbours gives, for each of the s x s pixels of a cell,
    F.interpolate's bilinear weights (align_corners=False), floored at 1e-3: the convex upsampler's start."""
    u = (torch.arange(s) + 0.5) / s - 0.5                                      # pixel centres, cell units
    w = torch.stack([(-u).clamp_min(0), 1 - u.abs(), u.clamp_min(0)])          # (3 neighbours, s)
    w2 = w.view(3, 1, s, 1) * w.view(1, 3, 1, s)                               # (3, 3, s, s)
    return (w2.reshape(9, s * s) + 1e-3).log().flatten()


class ConvexUpsampler(nn.Module):
    """Upsamples the cost volume by s with, for each full-resolution pixel, its own convex combination of the 3x3
    coarse cells around it (RAFT's upsampler, Teed and Deng 2020), the weights predicted from the coarse features
    and the s x s pixels of the image in each cell. It starts as bilinear upsampling and can learn to take a pixel's
    cost from the cells on its own side of an edge, which a fixed interpolation cannot: that is what keeps the
    foreground from fattening into the background by up to a cell (s px) at every depth edge.

    `guide` > 0 also lowers each cell's logit at a pixel by guide x the warping error there of that cell's own
    disparity (neighbour_errors; the cell's soft-argmin): a pixel near an edge takes its
    cost from the cell whose disparity matches it. The image says where an edge may be; the warping error says on
    which side a pixel is, also where the image shows no edge. It can only choose among the cells' disparities: it
    does not help a net that predicts one disparity everywhere (random dots, early on). No weights: the term is
    computed, not learned, and needs no gradient."""

    def __init__(self, features: int, scale: int, hidden: int = 64, guide: float = 0.0):
        super().__init__()
        self.s = scale
        self.guide = guide
        self.net = nn.Sequential(nn.Conv2d(features + 3 * scale * scale, hidden, 3, padding=1),
                                 nn.LeakyReLU(0.1, inplace=True), nn.Conv2d(hidden, 9 * scale * scale, 1))
        with torch.no_grad():   # the start: bilinear (osn.network.init_weights zeroes net.2's weight, keeps this)
            self.net[2].bias.copy_(bilinear_logits(scale))

    def forward(self, cost: torch.Tensor, feats: torch.Tensor, image: torch.Tensor,
                other: torch.Tensor) -> torch.Tensor:
        # cost (B, L, h, w), feats (B, F, h, w), image and other view (B, 3, h*s, w*s) -> (B, L, h*s, w*s)
        b, levels, h, w = cost.shape
        s = self.s
        logits = self.net(torch.cat([feats, F.pixel_unshuffle(image, s)], 1)).view(b, 9, s * s, h, w)
        if self.guide > 0:
            logits = logits - self.guide * neighbour_errors(cost, image, other)
        weights = torch.softmax(logits, dim=1)
        around = F.unfold(F.pad(cost, (1, 1, 1, 1), mode="replicate"), 3).view(b, levels, 9, h, w)
        up = torch.einsum("bknhw,blkhw->blnhw", weights, around)                 # (B, L, s*s, h, w)
        return F.pixel_shuffle(up.reshape(b, levels * s * s, h, w), s)


@torch.no_grad()
def neighbour_errors(cost: torch.Tensor, image: torch.Tensor, other: torch.Tensor) -> torch.Tensor:
    """(B, 9, s*s, h, w): at each full-resolution pixel x, the warping error of the disparity d of each of the 3x3
    coarse cells around its own, in the order of ConvexUpsampler.forward: |g(y) - g'(y - d)| averaged over the
    3x3 pixels y around x, g and g' the grey levels of image and other. cost (B, L, h, w), level k at disparity
    s * k; image, other (B, 3, h*s, w*s). The window's pixels are stacked as channels and warped together, so
    that all of them are scored with x's candidates, also where the window reaches into the next cell. A cell's
    disparity is its soft-argmin, as the network's own."""
    b, _, h, w = cost.shape
    s = image.shape[2] // h
    disp = s * soft_argmin(cost.float())                                  # (B, 1, h, w) in px
    cells = F.unfold(F.pad(disp, (1, 1, 1, 1), mode="replicate"), 3).view(b, 9, h, w)
    windows = [F.unfold(F.pad(t.float().mean(1, keepdim=True), (1, 1, 1, 1), mode="replicate"), 3)
               .view(b, 9, h * s, w * s) for t in (image, other)]               # (B, 3x3 window, H, W)
    recon, _ = warp(windows[1], F.interpolate(cells, scale_factor=s), sign=-1)  # all nine cells in one sampling
    recon = recon.view(b, 9, 9, h * s, w * s).transpose(1, 2)                   # (B, cell, window, H, W)
    err = (recon - windows[0].unsqueeze(1)).abs().mean(2)                        # (B, 9 cells, H, W)
    return F.pixel_unshuffle(err, s).view(b, 9, s * s, h, w).to(cost.dtype)
