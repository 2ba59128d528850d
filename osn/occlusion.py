"""Occlusions: the left-right check and the fill from the background that classical stereo gives its maps
(Hirschmüller's SGM; OpenCV's disp12MaxDiff; the KITTI devkit's interpolateBackground). SGBM's maps get them
(osn.baselines)."""
from __future__ import annotations

import numpy as np


def fill_holes(disp: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """Fill the pixels that are not `valid` (default: <= 0 or non-finite) along each row with the smaller of the
    nearest valid neighbours on either side, as the KITTI devkit's interpolateBackground does."""
    out = disp.astype(np.float32).copy()
    valid = np.isfinite(out) & (out > 0) if valid is None else valid
    h, w = out.shape
    idx = np.where(valid, np.arange(w)[None, :], -1)
    left_idx = np.maximum.accumulate(idx, axis=1)                                 # last valid at or before x
    right_idx = np.flip(np.minimum.accumulate(np.flip(np.where(valid, np.arange(w)[None], w), 1), axis=1), 1)
    rows = np.arange(h)[:, None]
    left_val = np.where(left_idx >= 0, out[rows, left_idx.clip(0)], np.inf)
    right_val = np.where(right_idx < w, out[rows, right_idx.clip(max=w - 1)], np.inf)
    fill = np.minimum(left_val, right_val)
    fill[~np.isfinite(fill)] = 0.0
    return np.where(valid, out, fill).astype(np.float32)


def left_right_check(disp_left: np.ndarray, disp_right: np.ndarray, max_diff: float = 1.0) -> np.ndarray:
    """The left pixels that the right map confirms: x - d_L(x) lies in the image and |d_L(x) - d_R(x - d_L(x))| is
    at most max_diff px (d_R at the nearest pixel; right disparity d_R: x_L = x_R + d_R)."""
    h, w = disp_left.shape
    target = np.arange(w)[None, :] - disp_left
    back = disp_right[np.arange(h)[:, None], np.clip(np.rint(np.nan_to_num(target)), 0, w - 1).astype(int)]
    return (target >= -0.5) & (np.abs(disp_left - back) <= max_diff)

