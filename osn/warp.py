"""The warp (§4.2): one view sampled at the positions the disparity maps it to. The loss scores the warped image,
the convex upsampler's guide scores each coarse cell's disparity with it."""
from __future__ import annotations

import torch
import torch.nn.functional as F


def warp(source: torch.Tensor, disp: torch.Tensor, *, sign: int | torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Sample `source` at (x + sign * disp, y), bilinear and differentiable in `disp`.

    sign=-1 rebuilds the left view from the right one with d_L; sign=+1 the right view from the left one with
    d_R; a (B, 1, 1, 1) tensor of signs does both in one batch. Returns the warped image and a mask of pixels
    whose source lies inside the image (§ "pixels that warp outside the image must not pull the loss").
    `disp` may hold K disparities per pixel, (B, K, H, W): the image is then warped by each in one sampling, as
    (B, C, K * H, W) with the k-th in rows k * H to (k + 1) * H, and the mask is (B, K, H, W).
    """
    b, _, h, w = source.shape
    xs = torch.arange(w, device=disp.device, dtype=disp.dtype).view(1, 1, 1, w) + sign * disp
    ys = torch.arange(h, device=disp.device, dtype=disp.dtype).view(1, 1, h, 1).expand_as(xs)
    grid = torch.stack([2 * xs / (w - 1) - 1, 2 * ys / (h - 1) - 1], dim=-1).view(b, -1, w, 2)   # (B, K*H, W, 2)
    warped = F.grid_sample(source, grid, mode="bilinear", padding_mode="border", align_corners=True)
    inside = ((xs >= 0) & (xs <= w - 1)).to(source.dtype)
    return warped, inside
