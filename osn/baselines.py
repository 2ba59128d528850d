"""OpenCV's StereoSGBM, the classical baseline every comparison in this project is made against, and `run_sgbm`,
its counterpart of `osn.run_online`: the CLI and the notebooks score both the same way."""
from __future__ import annotations

import math
import time

import cv2
import numpy as np

from .config import Config
from .data import resize_frame
from .metrics import frame_metrics, to_resolution
from .occlusion import fill_holes
from .online import FrameResult, network_max_disp


def sgbm(left: np.ndarray, right: np.ndarray, *, max_disp: int, block: int = 3) -> np.ndarray:
    """Left disparity (px, float32) of a float RGB pair in [0, 1], StereoSGBM as a careful user runs it
    (sgbm_matcher), and the holes (failed checks, speckles) filled along the row from the background."""
    disp = sgbm_matcher(max_disp=max_disp, block=block).compute(to8(left), to8(right)).astype(np.float32) / 16.0
    return fill_holes(disp)


def to8(image: np.ndarray) -> np.ndarray:
    """A float RGB image in [0, 1] as OpenCV's 8-bit BGR."""
    return np.ascontiguousarray((np.clip(image, 0, 1) * 255).astype(np.uint8)[..., ::-1])


def run_sgbm(cfg: Config, frames):
    """OpenCV SGBM on each frame at the network's input size, like the network sees it, scored the same way."""
    for index, frame in enumerate(frames):
        start = time.perf_counter()
        h, w = frame.left.shape[:2]
        small = resize_frame(frame, cfg.height, cfg.width)
        disp = to_resolution(sgbm(small.left, small.right, max_disp=network_max_disp(cfg, w)), (h, w))
        yield FrameResult(index, frame.name, math.nan, {}, frame_metrics(disp, frame), time.perf_counter() - start,
                          "sgbm", disp, None)


def sgbm_matcher(*, max_disp: int, block: int = 3):
    """cv2.StereoSGBM as a careful user runs it: the full 8-path mode (STEREO_SGBM_MODE_HH), block b = 3,
    P1 = 8*3*b^2 and P2 = 32*3*b^2 (OpenCV's stereo_match.py sample), uniqueness 10, speckle window 100, range 32,
    disp12MaxDiff 1, the search range 0..max_disp rounded up to a multiple of 16."""
    num = int(np.ceil((max_disp + 1) / 16)) * 16
    return cv2.StereoSGBM_create(minDisparity=0, numDisparities=num, blockSize=block, P1=8 * 3 * block ** 2,
                                 P2=32 * 3 * block ** 2, disp12MaxDiff=1, uniquenessRatio=10, speckleWindowSize=100,
                                 speckleRange=32, mode=cv2.STEREO_SGBM_MODE_HH)


def sgbm_pseudo_gt(frame, *, max_disp: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Pseudo ground truth for a frame without any: 8-path SGBM (sgbm_matcher) at the frame's full resolution, left
    and right maps, kept where they agree (|d_L(x) - d_R(x - d_L(x))| <= 1 px, osn.occlusion.left_right_check) and
    nothing filled. A diagnostic to score against, never to learn from: it is right where SGBM is, so it favours
    SGBM and says nothing where SGBM fails (no texture, occlusions, the leftmost max_disp columns).
    max_disp: px of the frame, default a quarter of its width. Returns (disparity with nan where unknown, mask)."""
    from .occlusion import left_right_check

    matcher = sgbm_matcher(max_disp=max_disp or frame.left.shape[1] // 4)
    left, right = to8(frame.left), to8(frame.right)
    disp_left = matcher.compute(left, right).astype(np.float32) / 16.0
    mirrored = matcher.compute(np.ascontiguousarray(right[:, ::-1]), np.ascontiguousarray(left[:, ::-1]))
    disp_right = np.ascontiguousarray(mirrored[:, ::-1]).astype(np.float32) / 16.0    # x_L = x_R + d_R
    valid = (disp_left > 0) & left_right_check(disp_left, disp_right)
    return np.where(valid, disp_left, np.nan).astype(np.float32), valid
