"""The map's sub-pixel step (osn's, not the paper's): soft-argmin over the cost's levels, `scale` px apart, puts a
disparity between two levels only as finely as the softmax's mass is split between them (on the shared Middlebury
venus, osn's bad-1px errors lie mostly where the ground truth is between two levels, few where it is on one).
At the frame's size (kept between the network input's and Config.subpixel_size times it), each pixel's disparity
moves to the minimum, within +-radius px of the input, of the loss's own data term (osn.loss.data_error) averaged
over a window of WINDOW px of the input (the same part of the scene at any size), a parabola through the minimum and
its neighbours placing it between the candidates. The window's mean is a box's or (Config.subpixel_guided) He et
al.'s colour guided filter's over the same window, the aggregation of Rhemann et al.'s Fast Cost-Volume Filtering
(CVPR 2011) with its eps: a locally linear model of the data term in the left view's colours, so that where the
view has edges the mean follows them, and where it is flat it averages wider (the filter's two passes). The map
only: the loss and the learning are the same."""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from .data.frame import to_tensor
from .loss import LossWeights, data_error
from .metrics import to_resolution
from .warp import warp

STEPS = 3      # candidates on each side of the map's disparity, radius / STEPS px apart
WINDOW = 11    # px of the input: the data term is averaged over this square window (one pixel's error is noise)


def step_map(disp: np.ndarray, inputs: tuple[torch.Tensor, torch.Tensor], views: tuple[np.ndarray, np.ndarray], *,
             radius: float, most: float, w: LossWeights, guided: bool = False) -> np.ndarray:
    """disp (h, w) px at the network input's size, inputs that input ((1, 3, h, w) tensors), views the frame's
    ((H, W, 3) in [0, 1]) -> disp stepped by subpixel_step at the frame's size clamped between the input's and
    `most` times it each way (the frame's views resized there), radius and WINDOW px of the input; at that size."""
    (h, wi), frame = disp.shape, views[0].shape[:2]
    size = tuple(min(max(n0, n), round(most * n)) for n0, n in zip(frame, (h, wi)))
    if size != (h, wi):
        inputs = [to_tensor(v, *size, inputs[0].device) for v in views]
    f = size[1] / wi
    return subpixel_step(to_resolution(disp, size), *inputs, radius=radius * f, w=w,
                         window=2 * round((WINDOW * f - 1) / 2) + 1,       # the odd window nearest WINDOW x f
                         guided=guided)


def subpixel_step(disp: np.ndarray, left: torch.Tensor, right: torch.Tensor, *, radius: float,
                  w: LossWeights, window: int = WINDOW, guided: bool = False) -> np.ndarray:
    """disp (H, W) px, left and right the views at that size, (1, 3, H, W) in [0, 1] -> disp moved by at most
    radius px, the data term averaged over a window x window square (a box's mean, or guided: GuidedMean's). A
    pixel whose minimum is an end of the search, or beside a candidate that warps from outside the image, keeps its
    disparity."""
    d = torch.from_numpy(np.ascontiguousarray(disp, np.float32)).to(left.device)          # (H, W)
    offsets = torch.linspace(-radius, radius, 2 * STEPS + 1, device=left.device)
    errors = []
    with torch.no_grad():
        mean = GuidedMean(left, window // 2) if guided else lambda x: box(x, window // 2)
        # one candidate at a time: a few images' memory at any size, and in cache (all 7 in one batch through
        # warp's K disparities: the same output bit for bit, 1.4x slower at 256x320 on one thread)
        for offset in offsets:
            recon, inside = warp(right, (d + offset)[None, None], sign=-1)
            e = mean(data_error(left, recon, lambda1=w.lambda1, lambda2=w.lambda2, census=w.census))
            errors.append(e.masked_fill(inside == 0, float("inf"))[0, 0])
        e = torch.stack(errors)                                               # (2 STEPS + 1, H, W)
        k = e.argmin(0).clamp(1, 2 * STEPS - 1)[None]
        e0, before, after = (e.gather(0, k + i)[0] for i in (0, -1, 1))
        curvature = before - 2 * e0 + after
        inner = (e0 < before) & (e0 <= after) & torch.isfinite(curvature) & (curvature > 0)
        shift = (0.5 * (before - after) / curvature.clamp_min(1e-12)).clamp(-0.5, 0.5)
        moved = d + offsets[k[0]] + shift * (offsets[1] - offsets[0])
        return torch.where(inner, moved, d).cpu().numpy()


EPS = 1e-4     # the guided filter's regularization (Rhemann et al.'s FCVF: r 9, eps 0.0001, images in [0, 1])


def box(x: torch.Tensor, r: int) -> torch.Tensor:
    """The mean of x ((N, C, H, W)) over each (2r + 1)^2 window (inside the image), as the mean of its rows' means
    (equal to float rounding; a 2D pool costs window^2 a pixel: 5x slower at 21 px, 375x1024, one thread)."""
    x = F.avg_pool2d(x, (1, 2 * r + 1), 1, (0, r), count_include_pad=False)
    return F.avg_pool2d(x, (2 * r + 1, 1), 1, (r, 0), count_include_pad=False)


class GuidedMean:
    """He et al.'s colour guided filter (the aggregation of FCVF): an edge-aware window mean of a (1, 1, H, W) input,
    guided by `guide` ((1, 3, H, W)), radius r, the guide's statistics made once for every input."""

    def __init__(self, guide: torch.Tensor, r: int, eps: float = EPS):
        self.guide, self.r = guide, r
        self.mean_i = box(guide, r)                                              # (1, 3, H, W)
        outer = lambda x: (x[:, :, None] * x[:, None]).flatten(1, 2)             # noqa: E731  (1, 9, H, W)
        cov = box(outer(guide), r) - outer(self.mean_i)
        cov = cov[0].permute(1, 2, 0).reshape(*guide.shape[2:], 3, 3) + eps * torch.eye(3, device=guide.device)
        self.inv = torch.linalg.inv(cov)                                         # (H, W, 3, 3)

    def __call__(self, p: torch.Tensor) -> torch.Tensor:
        mean_p, mean_ip = box(torch.cat([p, self.guide * p], 1), self.r).split([1, 3], 1)   # one pool for both
        a = torch.einsum("hwij,jhw->ihw", self.inv, (mean_ip - self.mean_i * mean_p)[0])[None]   # (1, 3, H, W)
        b = mean_p - (a * self.mean_i).sum(1, keepdim=True)
        mean_a, mean_b = box(torch.cat([a, b], 1), self.r).split([3, 1], 1)
        return (mean_a * self.guide).sum(1, keepdim=True) + mean_b
