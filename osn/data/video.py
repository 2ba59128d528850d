"""Stereo video files, decoded frame by frame with OpenCV (cv2.VideoCapture) and never held whole in memory: one file
with both views side by side ("sbs") or top and bottom ("tab"), each view at full or half size, or one file per
view."""
from __future__ import annotations

import math
import os
import re
import warnings
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from .frame import Frame
from .io import DataError

LAYOUTS = ("sbs", "tab")
# FFmpeg's own log lines (e.g. "moov atom not found") would break a bad file's one-line error; OpenCV reads this
# once, when it first opens a video
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")


class Capture:
    """One video file opened for reading: its frame rate, frame count (as the container states it) and frame size
    (width, height), checked by decoding its first frame."""

    def __init__(self, path):
        self.path = Path(path)
        if not self.path.is_file():
            raise DataError(f"{self.path}: no such video file")
        capture = self.open()
        try:
            ok, image = capture.read()
            self.fps = capture.get(cv2.CAP_PROP_FPS)
            self.count = max(0, int(capture.get(cv2.CAP_PROP_FRAME_COUNT)))
        finally:
            capture.release()
        if not ok or image is None:
            raise DataError(f"{self.path}: no frames (an empty video, or a codec OpenCV cannot decode)")
        self.size = (image.shape[1], image.shape[0])

    def open(self) -> cv2.VideoCapture:
        capture = cv2.VideoCapture(str(self.path))
        if not capture.isOpened():
            raise DataError(f"{self.path}: not a video file OpenCV can open")
        return capture


def frame_number(position: int | str | None, fps: float, *, what: str) -> int | None:
    """A frame number (an int or digits) or seconds ("12.5s") as the number of the frame there."""
    if position is None or isinstance(position, int):
        return position
    text = str(position).strip()
    if re.fullmatch(r"\d+", text):
        return int(text)
    if not re.fullmatch(r"\d+(\.\d*)?s", text):
        raise DataError(f"{what} {position!r}: expected a frame number or seconds (e.g. 12.5s)")
    if not fps > 0:
        raise DataError(f"{what} {position!r}: the video states no frame rate; give a frame number")
    return round(float(text[:-1]) * fps)


class StereoVideo:
    """The frames of a stereo video (osn.data.Frame, no ground truth), named by their frame number in the file and
    their time: "000300_12.500s".

    Either `path`, one file holding both views as `layout` says (sbs: left | right, tab: left over right; `swap`:
    the other order; `half`: each view squeezed to half the frame's width, or height, and stretched back), or
    `left` and `right`, a file per view of the same size (of different lengths, it stops at the shorter, with a
    warning). `start` (inclusive) and `end` (exclusive): frame numbers or seconds ("12.5s"); `stride` K: every
    K-th frame from start. Iterating decodes the files from their start each time (frames before `start` are
    grabbed without being converted, so that the frames are exactly the same ones however a run is split).
    """

    def __init__(self, path=None, *, left=None, right=None, layout: str = "sbs", half: bool = False,
                 swap: bool = False, start: int | str | None = None, end: int | str | None = None, stride: int = 1):
        if (path is None) == (left is None or right is None) or (left is None) != (right is None):
            raise DataError("a stereo video is one file (path) or two (left and right)")
        if layout not in LAYOUTS:
            raise DataError(f"layout {layout!r}: expected one of {', '.join(LAYOUTS)}")
        if stride < 1:
            raise DataError(f"stride {stride}: must be at least 1")
        self.captures = [Capture(p) for p in ((path,) if path is not None else (left, right))]
        self.layout, self.half, self.swap, self.stride = layout, half, swap, stride
        first = self.captures[0]
        if len(self.captures) == 2:
            other = self.captures[1]
            if other.size != first.size:
                raise DataError(f"{other.path}: frames of {other.size[0]}x{other.size[1]}, the left video's are "
                                f"{first.size[0]}x{first.size[1]}")
            if other.count != first.count:
                warnings.warn(f"{first.path} has {first.count} frames, {other.path} {other.count}: stopping at the "
                              "shorter", stacklevel=2)
        else:
            axis = 0 if layout == "sbs" else 1
            if first.size[axis] % 2:
                raise DataError(f"{first.path}: {'width' if axis == 0 else 'height'} {first.size[axis]} is odd, so "
                                f"the {'side-by-side' if axis == 0 else 'top-and-bottom'} halves differ; is the "
                                f"layout {LAYOUTS[1 - LAYOUTS.index(layout)]}?")
        self.source_fps = first.fps if first.fps > 0 and math.isfinite(first.fps) else None
        count = min(c.count for c in self.captures) or None         # None: the container does not say
        self.start = frame_number(start, self.source_fps, what="start") or 0
        self.end = frame_number(end, self.source_fps, what="end")
        self.end = count if self.end is None else self.end if count is None else min(self.end, count)
        if self.end is not None and self.end <= self.start:
            raise DataError(f"{first.path}: no frames from frame {self.start} to {self.end} (it has {count})")

    @property
    def fps(self) -> float | None:
        """The frame rate of the frames yielded (the file's over the stride); None if the file states none."""
        return None if self.source_fps is None else self.source_fps / self.stride

    def after(self, n: int) -> "StereoVideo":
        """The same video without its first n frames (as yielded: n strides), for a run that continues."""
        later = object.__new__(StereoVideo)
        later.__dict__.update(self.__dict__, start=self.start + n * self.stride)
        return later

    def __len__(self) -> int:
        """The number of frames yielded, from the container's frame count (0 if it states none)."""
        return max(0, math.ceil((self.end - self.start) / self.stride)) if self.end else 0

    def __iter__(self) -> Iterator[Frame]:
        captures = [c.open() for c in self.captures]
        try:
            for _ in range(self.start):
                if not all(c.grab() for c in captures):
                    return
            index = self.start
            while self.end is None or index < self.end:
                images = [c.read()[1] for c in captures]
                if any(image is None for image in images):
                    return
                left, right = self.views(*images)
                t = index / self.source_fps if self.source_fps else 0.0
                yield Frame(left=left, right=right, name=f"{index:06d}_{t:.3f}s")
                for _ in range(self.stride - 1):
                    if not all(c.grab() for c in captures):
                        return
                index += self.stride
        finally:
            for c in captures:
                c.release()

    def views(self, *images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The (left, right) float32 RGB views of one decoded BGR frame (one file) or two."""
        if len(images) == 1:
            [image] = images
            h, w = image.shape[:2]
            images = ((image[:, :w // 2], image[:, w // 2:]) if self.layout == "sbs" else
                      (image[:h // 2], image[h // 2:]))
            if self.half:
                images = [cv2.resize(v, (w, h), interpolation=cv2.INTER_LINEAR) for v in images]
        left, right = (cv2.cvtColor(v, cv2.COLOR_BGR2RGB).astype(np.float32) / np.float32(255) for v in images)
        return (right, left) if self.swap else (left, right)
