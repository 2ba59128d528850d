"""The map's weighted median (osn's, not the paper's): osn's bad-1px on the shared Middlebury scenes is behind SGBM's
near depth edges and ahead away from them. A pixel's disparity is replaced by the weighted median of its
(2 RADIUS + 1)^2 neighbours', each weighted as in a bilateral filter by its distance and its colour's distance to the
pixel's in the left view, so that the map's edges move to the image's: the post-processing of Fast Cost-Volume
Filtering (Rhemann et al., CVPR 2011) with the parameters of Tan and Monasse's IPOL implementation of it, on the
pixels that fail the left-right check (those the fill sets, as FCVF) or on every pixel (as Ma et al., CVPR 2013,
refine a map). The map only: the loss and the learning are the same."""
from __future__ import annotations

import numpy as np
import torch

RADIUS = 19                   # px: the window is (2 RADIUS + 1)^2
SIGMA_SPACE = 9.0             # px: the weight exp(-|dp|^2 / SIGMA_SPACE^2 - |dI|^2 / SIGMA_COLOR^2)
SIGMA_COLOR = 25.5 / 255      # of an RGB image in [0, 1] (IPOL's 25.5 of 0-255); |dI|^2 summed over the channels
CHUNK = 1024                  # pixels at a time: (CHUNK, window^2) arrays, a few MB at radius 19, kept in cache


def weighted_median(disp: np.ndarray, guide: torch.Tensor, *, where: np.ndarray | None = None,
                    radius: int = RADIUS) -> np.ndarray:
    """disp (h, w) px, guide the left view at that size ((1, 3, h, w) in [0, 1]) -> disp with each pixel of `where`
    ((h, w) bool; None: every pixel) set to its weighted median: the smallest of its neighbours' disparities whose
    weights, summed in the disparities' order, reach half of all of them (neighbours outside the image do not
    count). On the CPU, in numpy: one sort of integer keys (a disparity's order, then its place in the window)
    per pixel, several times faster than torch's sort of the values."""
    h, w = disp.shape
    r = radius
    wide = w + 2 * r
    dy, dx = np.mgrid[-r:r + 1, -r:r + 1]
    spatial = (-(dy ** 2 + dx ** 2) / SIGMA_SPACE ** 2).reshape(1, -1).astype(np.float32)   # (1, window^2)
    offsets = (dy * wide + dx).reshape(1, -1)
    place = np.arange(offsets.shape[1])
    bits = (len(place) - 1).bit_length()
    values = np.pad(np.asarray(disp, np.float32), r, constant_values=np.inf).reshape(-1)   # outside: inf, weight 0
    ordered = np.append(values, np.float32([np.inf, -np.inf])).view(np.int32)       # the infinities last
    ordered = (ordered ^ ((ordered >> 31) & 0x7FFFFFFF)).astype(np.int64) << bits   # floats' order as integers'
    highest, lowest = ordered[-2:]                                                  # inf's and -inf's keys
    colours = np.pad(guide[0].detach().float().cpu().numpy(), ((0, 0), (r, r), (r, r))).reshape(3, -1)
    ys, xs = np.nonzero(np.ones((h, w), bool) if where is None else where)
    out = np.array(disp, np.float32)
    for start in range(0, len(ys), CHUNK):
        y, x = ys[start:start + CHUNK], xs[start:start + CHUNK]
        centre = ((y + r) * wide + x + r)[:, None]
        near = centre + offsets                                                      # (n, window^2)
        weight = np.zeros(near.shape, np.float32)
        for channel in colours:                                                      # - |dI|^2 / SIGMA_COLOR^2
            d = channel[near]
            d -= channel[centre]
            d *= d
            weight -= d
        weight = np.exp(weight / SIGMA_COLOR ** 2 + spatial)
        keys = ordered[near]
        weight[(keys == highest) | (keys == lowest)] = 0.0                           # inf: outside the image
        order = np.sort(keys | place, 1) & ((1 << bits) - 1)                         # each row's places, by value
        cumulative = np.cumsum(np.take_along_axis(weight, order, 1), 1)
        pick = np.minimum((cumulative < 0.5 * cumulative[:, -1:]).sum(1), len(place) - 1)
        rows = np.arange(len(y))
        out[y, x] = values[near[rows, order[rows, pick]]]
    return out
