"""The stereo frame every source yields, its resizing, and the lazy sequence type the sources return."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable, Iterator

import cv2
import numpy as np
import torch


@dataclass
class Frame:
    left: np.ndarray                    # (H, W, 3) float32 RGB in [0, 1]
    right: np.ndarray                   # (H, W, 3) float32 RGB in [0, 1]
    disp: np.ndarray | None = None      # (H, W) float32 left-view disparity, px of this width; nan where unknown
    valid: np.ndarray | None = None     # (H, W) bool: ground truth known
    noc: np.ndarray | None = None       # (H, W) bool: valid and visible in the right view
    name: str = ""
    focal: float | None = None          # px at this frame's width
    baseline: float | None = None       # m
    condition: str | None = None        # e.g. "spring", "dawn", "night"


def resize_image(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """An image at (height, width): by area where it shrinks both ways, else bilinear; the network's input and a
    frame's views are resized by this one rule."""
    if image.shape[:2] == (height, width):
        return image
    h, w = image.shape[:2]
    interp = cv2.INTER_AREA if height <= h and width <= w else cv2.INTER_LINEAR
    return cv2.resize(image, (width, height), interpolation=interp)


def to_tensor(image: np.ndarray, height: int, width: int, device) -> torch.Tensor:
    """(H, W, 3) float image -> (1, 3, height, width) float32 tensor on device, resized by resize_image."""
    image = resize_image(image, height, width)
    return torch.from_numpy(np.ascontiguousarray(image, dtype=np.float32)).permute(2, 0, 1)[None].to(device)


def resize_frame(frame: Frame, height: int, width: int) -> Frame:
    """Images by resize_image; ground truth by nearest neighbour, disparity times the width ratio (a predicted map
    goes the other way by osn.metrics.to_resolution: bilinear, as it is dense and smooth)."""
    h, w = frame.left.shape[:2]
    if (h, w) == (height, width):
        return frame
    ratio = width / w

    def image(a):
        return np.clip(resize_image(a, height, width), 0.0, 1.0).astype(np.float32)

    def nearest(a):
        return cv2.resize(a, (width, height), interpolation=cv2.INTER_NEAREST_EXACT)

    def mask(m):
        return None if m is None else nearest(m.astype(np.uint8)).astype(bool)

    disp = None if frame.disp is None else (nearest(frame.disp.astype(np.float32)) * np.float32(ratio))
    return dataclasses.replace(
        frame, left=image(frame.left), right=image(frame.right), disp=disp, valid=mask(frame.valid),
        noc=mask(frame.noc), focal=None if frame.focal is None else frame.focal * ratio)


class FrameSequence:
    """n frames made on demand by load(i): indexable, sized, re-iterable."""

    def __init__(self, n: int, load: Callable[[int], Frame]):
        self.n, self.load = n, load

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> Frame:
        if not -self.n <= i < self.n:
            raise IndexError(i)
        return self.load(i % self.n)

    def __iter__(self) -> Iterator[Frame]:
        return (self.load(i) for i in range(self.n))

    def head(self, n: int) -> "FrameSequence":
        return FrameSequence(min(n, self.n), self.load)


def noc_from_disparity(disp: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Pixels of a left-view ground truth that no nearer pixel hides in the right view (forward warp, z-buffer)."""
    h, w = disp.shape
    d = np.where(valid, disp, -np.inf)
    rows = np.repeat(np.arange(h), w).reshape(h, w)
    target = np.round(np.arange(w)[None, :] - np.nan_to_num(disp, nan=0.0)).astype(np.int64)
    inside = valid & (target >= 0) & (target < w)
    nearest = np.full((h, w), -np.inf)
    np.maximum.at(nearest, (rows[inside], target[inside]), d[inside])
    seen = np.zeros((h, w), dtype=bool)
    seen[inside] = d[inside] >= nearest[rows[inside], target[inside]] - 0.5
    return seen


def concat(sequences) -> FrameSequence:
    """One FrameSequence after another."""
    sequences = list(sequences)
    starts = np.cumsum([0] + [len(s) for s in sequences])

    def load(i: int) -> Frame:
        k = int(np.searchsorted(starts, i, side="right")) - 1
        return sequences[k][i - starts[k]]

    return FrameSequence(int(starts[-1]), load)
