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


def sgbm(left: np.ndarray, right: np.ndarray, *, max_disp: int, block: int = 5) -> np.ndarray:
    """Left disparity (px, float32) of a float RGB pair in [0, 1], with the parameters of OpenCV's stereo_match.py
    sample (P1 = 8*3*b^2, P2 = 32*3*b^2, uniqueness 10, speckle window 100, range 32, disp12MaxDiff 1), block b=5,
    the search range 0..max_disp rounded up to a multiple of 16, and holes filled along the row."""
    num = int(np.ceil((max_disp + 1) / 16)) * 16
    matcher = cv2.StereoSGBM_create(minDisparity=0, numDisparities=num, blockSize=block, P1=8 * 3 * block ** 2,
                                    P2=32 * 3 * block ** 2, disp12MaxDiff=1, uniquenessRatio=10,
                                    speckleWindowSize=100, speckleRange=32)
    to8 = lambda im: cv2.cvtColor((np.clip(im, 0, 1) * 255).astype(np.uint8), cv2.COLOR_RGB2BGR)  # noqa: E731
    disp = matcher.compute(to8(left), to8(right)).astype(np.float32) / 16.0
    return fill_holes(disp)


def run_sgbm(cfg: Config, frames):
    """OpenCV SGBM on each frame at the network's input size, like the network sees it, scored the same way."""
    for index, frame in enumerate(frames):
        start = time.perf_counter()
        h, w = frame.left.shape[:2]
        small = resize_frame(frame, cfg.height, cfg.width)
        disp = to_resolution(sgbm(small.left, small.right, max_disp=network_max_disp(cfg, w)), (h, w))
        yield FrameResult(index, frame.name, math.nan, {}, frame_metrics(disp, frame), time.perf_counter() - start,
                          "sgbm", disp, None)
