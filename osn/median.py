"""The map's weighted median (osn's, not the paper's): osn's bad-1px on the shared Middlebury scenes is behind SGBM's
near depth edges and ahead away from them. A pixel's disparity is replaced by the weighted median of its
(2 RADIUS + 1)^2 neighbours', each weighted as in a bilateral filter by its distance and its colour's distance to the
pixel's in the left view, so that the map's edges move to the image's: the post-processing of Fast Cost-Volume
Filtering (Rhemann et al., CVPR 2011) with the parameters of Tan and Monasse's IPOL implementation of it, on the
pixels the fill set (as FCVF) or on every pixel (as Ma et al., CVPR 2013, refine a map). The map only: the loss and
the learning are the same."""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

RADIUS = 19                   # px: the window is (2 RADIUS + 1)^2
SIGMA_SPACE = 9.0             # px: the weight exp(-|dp|^2 / SIGMA_SPACE^2 - |dI|^2 / SIGMA_COLOR^2)
SIGMA_COLOR = 25.5 / 255      # of an RGB image in [0, 1] (IPOL's 25.5 of 0-255); |dI|^2 summed over the channels
CHUNK = 4096                  # pixels at a time: (CHUNK, window^2) arrays, a few tens of MB at radius 19


def weighted_median(disp: np.ndarray, guide: torch.Tensor, *, where: np.ndarray | None = None,
                    radius: int = RADIUS) -> np.ndarray:
    """disp (h, w) px, guide the left view at that size ((1, 3, h, w) in [0, 1]) -> disp with each pixel of `where`
    ((h, w) bool; None: every pixel) set to its weighted median: the smallest of its neighbours' disparities whose
    weights, summed in the disparities' order, reach half of all of them (neighbours outside the image do not
    count)."""
    h, w = disp.shape
    r, wide = radius, w + 2 * radius
    dy, dx = torch.meshgrid(*(torch.arange(-r, r + 1, device=guide.device),) * 2, indexing="ij")
    spatial = -(dy ** 2 + dx ** 2).reshape(1, -1).float() / SIGMA_SPACE ** 2         # (1, window^2)
    offsets = (dy * wide + dx).reshape(1, -1)
    d = torch.from_numpy(np.ascontiguousarray(disp, np.float32)).to(guide.device)
    values = F.pad(d[None, None], (r,) * 4, value=float("inf")).reshape(-1)          # outside: inf, weight 0
    colours = F.pad(guide.float(), (r,) * 4).reshape(3, -1)
    where = np.ones((h, w), bool) if where is None else where
    ys, xs = (torch.from_numpy(a).to(guide.device) for a in np.nonzero(where))
    out = d.clone()
    with torch.no_grad():
        for start in range(0, len(ys), CHUNK):
            y, x = ys[start:start + CHUNK], xs[start:start + CHUNK]
            centre = ((y + r) * wide + x + r)[:, None]
            near = centre + offsets                                                  # (n, window^2)
            v = values[near]
            distance = ((colours[:, near] - colours[:, centre]) ** 2).sum(0)
            weight = torch.exp(spatial - distance / SIGMA_COLOR ** 2).masked_fill(torch.isinf(v), 0.0)
            v, order = torch.sort(v, 1)
            cumulative = torch.cumsum(weight.gather(1, order), 1)
            pick = (cumulative < 0.5 * cumulative[:, -1:]).sum(1, keepdim=True).clamp(max=v.shape[1] - 1)
            out[y, x] = v.gather(1, pick)[:, 0]
    return out.cpu().numpy()
