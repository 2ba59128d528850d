"""open_source: one string names any stereo video osn can read or make."""
from __future__ import annotations

from itertools import islice
from pathlib import Path

from .folder import csv_list, folder, repeat
from .frame import FrameSequence, concat
from .io import DataError
from .kitti import kitti_odometry, kitti_raw, kitti_stereo
from .middlebury import middlebury, motorcycle
from .sceneflow import sceneflow
from .synthetic import driving, random_dot, seasons
from .synthia import synthia

SYNTHETIC = {"random_dot": random_dot, "driving": driving, "seasons": seasons}
READERS = {"kitti_raw": kitti_raw, "kitti_odometry": kitti_odometry, "kitti_stereo": kitti_stereo,
           "middlebury": middlebury, "sceneflow": sceneflow, "synthia": synthia}
SPECS = ("random_dot", "driving", "seasons", "motorcycle", *(f"{k}:<path>" for k in READERS),
         "folder:<left>,<right>[,<gt>]", "csv:<file>")


def open_source(spec: str, *, frames: int | None = None, height: int | None = None, width: int | None = None,
                max_disp: int | None = None, seed: int = 0):
    """A sequence of Frames from a spec (see SPECS).

    Synthetic sources are made at height x width (default 128x256) with `frames` frames (seasons: per condition,
    default 100); readers yield native frames and `frames` keeps the first ones; motorcycle repeats its one pair
    `frames` times (default 1), as the paper turns Middlebury pairs into videos.
    """
    name, _, arg = spec.partition(":")
    name = name.strip().lower()
    if name in SYNTHETIC and not arg:
        size = dict(height=height or 128, width=width or 256, max_disp=max_disp, seed=seed)
        if name == "seasons":
            return seasons(frames_per_condition=frames or 100, **size)
        return SYNTHETIC[name](frames=frames or 100, **size)
    if name == "motorcycle" and not arg:
        return repeat(motorcycle(), frames or 1)
    if name in READERS and arg:   # several paths, comma-separated: one after another
        paths = arg.split(",")
        for path in paths:
            if not Path(path).exists():
                raise DataError(f"{path}: no such file or folder (source {spec!r}; valid: {', '.join(SPECS)})")
        return _head(concat(READERS[name](path) for path in paths), frames)
    if name == "folder" and arg:
        paths = arg.split(",")
        if len(paths) not in (2, 3):
            raise DataError(f"{spec}: folder needs <left>,<right>[,<gt>] (valid: {', '.join(SPECS)})")
        for path in paths:
            if not any(c in path for c in "*?[") and not Path(path).exists():
                raise DataError(f"{path}: no such file or folder (source {spec!r}; valid: {', '.join(SPECS)})")
        return _head(folder(*paths), frames)
    if name == "csv" and arg:
        if not Path(arg).is_file():
            raise DataError(f"{arg}: no such CSV file (source {spec!r}; valid: {', '.join(SPECS)})")
        return _head(csv_list(arg), frames)
    raise DataError(f"unknown source {spec!r}; valid: {', '.join(SPECS)}")


def _head(sequence, frames):
    if frames is None:
        return sequence
    if isinstance(sequence, FrameSequence):
        return sequence.head(frames)
    return list(islice(sequence, frames))
