"""Stereo and depth error metrics, each over a validity mask, computed at the ground truth's resolution."""
from __future__ import annotations

import cv2
import numpy as np


def to_resolution(disp: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Resize a disparity map to (H, W) = shape, its values scaled by the width ratio."""
    h, w = shape
    if disp.shape == (h, w):
        return disp.astype(np.float32)
    return cv2.resize(disp.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR) * (w / disp.shape[1])


def valid_mask(gt: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Ground truth that is 0 or non-finite is unknown."""
    valid = np.isfinite(gt) & (gt > 0)
    return valid if mask is None else valid & mask.astype(bool)


def disparity_metrics(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray | None = None,
                      taus: tuple[float, ...] = (1, 2, 3)) -> dict[str, float]:
    """EPE (mean absolute error, px), bad-tau (% of pixels off by more than tau px) and KITTI D1 (% off by more
    than 3 px AND more than 5 % of the true disparity). pred is resized to gt's resolution first."""
    pred = to_resolution(pred, gt.shape)
    valid = valid_mask(gt, mask)
    if not valid.any():
        return {}
    err = np.abs(pred[valid] - gt[valid])
    out = {"epe": float(err.mean())}
    out.update({f"bad{tau:g}": float(100 * (err > tau).mean()) for tau in taus})
    out["d1"] = float(100 * ((err > 3) & (err > 0.05 * gt[valid])).mean())
    return out


def depth_metrics(pred: np.ndarray, gt: np.ndarray, *, focal: float, baseline: float,
                  mask: np.ndarray | None = None, max_depth: float = 80.0) -> dict[str, float]:
    """The paper's KITTI table (Eigen et al. 2014): Abs Rel, Sq Rel, RMSE, RMSE log, delta < 1.25^k, with depth =
    focal * baseline / disparity (focal in px at gt's width), both depths capped at `max_depth` metres."""
    pred = to_resolution(pred, gt.shape)
    valid = valid_mask(gt, mask)
    if not valid.any():
        return {}
    fb = focal * baseline
    d_gt = np.minimum(fb / gt[valid], max_depth)
    d_pr = np.clip(fb / np.maximum(pred[valid], 1e-3), 1e-3, max_depth)
    ratio = np.maximum(d_gt / d_pr, d_pr / d_gt)
    return {
        "abs_rel": float(np.mean(np.abs(d_gt - d_pr) / d_gt)),
        "sq_rel": float(np.mean((d_gt - d_pr) ** 2 / d_gt)),
        "rmse": float(np.sqrt(np.mean((d_gt - d_pr) ** 2))),
        "rmse_log": float(np.sqrt(np.mean((np.log(d_gt) - np.log(d_pr)) ** 2))),
        "delta1": float(np.mean(ratio < 1.25)),
        "delta2": float(np.mean(ratio < 1.25 ** 2)),
        "delta3": float(np.mean(ratio < 1.25 ** 3)),
    }


def frame_metrics(pred: np.ndarray, frame) -> dict[str, float]:
    """Every metric that the frame's ground truth allows (osn.data.Frame: disp, valid, noc, focal, baseline)."""
    if frame.disp is None:
        return {}
    out = disparity_metrics(pred, frame.disp, frame.valid)
    if frame.noc is not None:
        out.update({f"{k}_noc": v for k, v in disparity_metrics(pred, frame.disp, frame.noc).items()})
    if frame.focal and frame.baseline:
        out.update(depth_metrics(pred, frame.disp, focal=frame.focal, baseline=frame.baseline, mask=frame.valid))
    return out


def evaluation_regions(frame, *, disp_gap: float = 2.0, discont_width: int = 9, textureless_width: int = 3,
                       textureless_thresh: float = 4.0) -> dict[str, np.ndarray]:
    """The masks of the regions of the Middlebury evaluation (Scharstein and Szeliski, IJCV 2002; the parameters
    and the definitions of their StereoMatch code), at the ground truth's resolution: all (ground truth known),
    nonocc (and visible in the right view), occ (known but occluded), disc (non-occluded, within a discont_width
    window of a ground-truth jump of disp_gap px or more between neighbours) and untex (non-occluded, where the
    squared horizontal difference of the colour channels, 0-255, the larger of a pixel's two, averaged over a
    textureless_width window, is under textureless_thresh squared). disc and untex may overlap. Unlike StereoMatch
    no border is left out, so that all and nonocc count the pixels of frame_metrics' bad1 and bad1_noc.
    frame: an osn.data.Frame with disp (and noc; without it every known pixel counts as non-occluded)."""
    gt = frame.disp
    known = valid_mask(gt, frame.valid)
    nonocc = known & valid_mask(gt, frame.noc)
    g = np.where(known, gt, np.nan)
    across, down = (np.abs(np.diff(g, axis=a)) >= disp_gap for a in (1, 0))   # nan (an unknown neighbour): no jump
    jump = np.zeros(gt.shape, bool)                               # both pixels of a jump
    jump[:, :-1] |= across
    jump[:, 1:] |= across
    jump[:-1] |= down
    jump[1:] |= down
    near = cv2.dilate(jump.astype(np.uint8), np.ones((discont_width, discont_width), np.uint8)).astype(bool)
    image = 255 * np.asarray(frame.left, np.float32)
    sq = (np.diff(image, axis=1) ** 2).mean(2)                    # (H, W-1): between x and x + 1
    sq = np.maximum(np.pad(sq, ((0, 0), (1, 0)), mode="edge"), np.pad(sq, ((0, 0), (0, 1)), mode="edge"))
    flat = cv2.blur(sq, (textureless_width, textureless_width)) < textureless_thresh ** 2
    return {"all": known, "nonocc": nonocc, "occ": known & ~nonocc, "disc": nonocc & near, "untex": nonocc & flat}


def region_errors(pred: np.ndarray, frame, tau: float = 1) -> dict[str, float]:
    """bad-tau (%) of pred in each of evaluation_regions(frame), then each region's share (%) of the known pixels."""
    regions = evaluation_regions(frame)
    pred = to_resolution(pred, frame.disp.shape)                  # once, not once per region
    bad = {f"bad{tau:g}_{name}": disparity_metrics(pred, frame.disp, mask, taus=(tau,)).get(f"bad{tau:g}", np.nan)
           for name, mask in regions.items()}
    known = max(1, int(regions["all"].sum()))
    return bad | {f"share_{name}": float(100 * mask.sum() / known) for name, mask in regions.items() if name != "all"}


def finite_mean(values) -> float:
    """Mean of the finite values; nan if there are none."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return float(values.mean()) if values.size else float("nan")

