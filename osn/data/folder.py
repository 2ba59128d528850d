"""Stereo videos from plain files: left/right folders or globs, a MADNet-style CSV list, or one pair repeated."""
from __future__ import annotations

import dataclasses
import glob
from pathlib import Path

from .frame import Frame, FrameSequence
from .io import DataError, check_size, disparity_format, read_disparity, read_image

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".ppm", ".pgm", ".bmp", ".tif", ".tiff", ".webp"}
GT_SUFFIXES = IMAGE_SUFFIXES | {".pfm", ".npy"}


def list_files(spec, suffixes=IMAGE_SUFFIXES) -> list[Path]:
    """A folder (its files sorted by name), a glob pattern, or a single file."""
    spec = str(spec)
    if any(c in spec for c in "*?["):
        files = [Path(p) for p in sorted(glob.glob(spec)) if Path(p).is_file()]
        if not files:
            raise DataError(f"{spec}: no file matches the pattern")
        return files
    path = Path(spec)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise DataError(f"{path}: no such folder or file")
    files = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in suffixes)
    if not files:
        raise DataError(f"{path}: folder holds no {'/'.join(sorted(s[1:] for s in suffixes))} files")
    return files


def pairs(lefts, rights, gts=None, *, gt_format=None, gt_scale=1.0, focal=None, baseline=None,
          where="") -> FrameSequence:
    """Frames from parallel lists of files, checked up front for counts and the first pair's sizes."""
    if len(lefts) != len(rights):
        raise DataError(f"{where or lefts[0].parent}: {len(lefts)} left images but {len(rights)} right images")
    if gts is not None and len(gts) != len(lefts):
        raise DataError(f"{where or gts[0].parent}: {len(gts)} ground-truth files for {len(lefts)} image pairs")
    first_left, first_right = read_image(lefts[0]), read_image(rights[0])
    check_size(first_right, first_left.shape, rights[0], what="right image")

    def load(i: int) -> Frame:
        left, right = read_image(lefts[i]), read_image(rights[i])
        check_size(right, left.shape, rights[i], what="right image")
        disp = valid = None
        if gts is not None and gts[i] is not None:
            disp, valid = read_disparity(gts[i], gt_format or disparity_format(gts[i]), gt_scale)
            check_size(disp, left.shape, gts[i])
        return Frame(left=left, right=right, disp=disp, valid=valid, name=lefts[i].stem, focal=focal,
                     baseline=baseline)

    return FrameSequence(len(lefts), load)


def folder(left, right, gt=None, *, gt_format: str | None = None, gt_scale: float = 1.0,
           focal: float | None = None, baseline: float | None = None) -> FrameSequence:
    """left, right, gt: each a folder (sorted by name), a glob pattern or a single file."""
    gts = None if gt is None else list_files(gt, GT_SUFFIXES)
    return pairs(list_files(left), list_files(right), gts, gt_format=gt_format, gt_scale=gt_scale, focal=focal,
                 baseline=baseline, where=f"{left} / {right}")


def csv_list(path, *, gt_format: str | None = None, gt_scale: float = 1.0, focal: float | None = None,
             baseline: float | None = None) -> FrameSequence:
    """Lines 'left,right[,gt]' with paths relative to the CSV's folder; blank and '#' lines are skipped."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such CSV file")
    rows = [[c.strip() for c in line.split(",")] for line in path.read_text().splitlines()
            if line.strip() and not line.lstrip().startswith("#")]
    if not rows:
        raise DataError(f"{path}: no image pairs listed")
    for n, row in enumerate(rows, 1):
        if len(row) not in (2, 3):
            raise DataError(f"{path}: line {n} has {len(row)} fields, expected left,right[,gt]")
    root = path.parent
    files = [[root / c for c in row] for row in rows]
    for row in files:
        for f in row:
            if not f.is_file():
                raise DataError(f"{path}: lists {f}, which does not exist")
    gts = [row[2] if len(row) == 3 else None for row in files]
    return pairs([r[0] for r in files], [r[1] for r in files], gts if any(gts) else None, gt_format=gt_format,
                 gt_scale=gt_scale, focal=focal, baseline=baseline, where=str(path))


def repeat(frames, n: int) -> FrameSequence:
    """Each frame (a Frame, or a sequence of them) n times in a row: the paper turns a Middlebury pair into a video
    (§5.3); several pairs give one video of n frames of each."""
    frames = [frames] if isinstance(frames, Frame) else frames
    frames = frames if isinstance(frames, (list, FrameSequence)) else list(frames)

    def load(i: int) -> Frame:
        frame = frames[i // n]
        return dataclasses.replace(frame, name=f"{frame.name}_{i % n:04d}")

    return FrameSequence(n * len(frames), load)
