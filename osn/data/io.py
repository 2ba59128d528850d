"""Reading and writing images and disparity maps in the stereo datasets' on-disk encodings."""
from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np

from ..errors import DataError


def read_image(path) -> np.ndarray:
    """(H, W, 3) float32 RGB in [0, 1], from 8- or 16-bit grey, RGB or RGBA files."""
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DataError(f"{path}: not a readable image")
    scale = {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0}.get(image.dtype, 1.0)
    image = image.astype(np.float32) / np.float32(scale)
    if image.ndim == 2:
        image = np.repeat(image[:, :, None], 3, axis=2)
    elif image.shape[2] == 4:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2RGB)
    elif image.shape[2] == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    else:
        raise DataError(f"{path}: {image.shape[2]} channels, expected 1, 3 or 4")
    return np.ascontiguousarray(np.clip(image, 0.0, 1.0))


def read_grey(path) -> np.ndarray:
    """A single-channel integer image; palette and 3-channel grey files are converted to grey."""
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)  # palette PNGs come back expanded to BGR
    if image is None:
        raise DataError(f"{path}: not a readable image")
    if image.ndim == 3:
        same = (image[:, :, 0] == image[:, :, 1]).all() and (image[:, :, 1] == image[:, :, 2]).all()
        image = image[:, :, 0] if same else cv2.cvtColor(image[:, :, :3], cv2.COLOR_BGR2GRAY)
    return image


def read_pfm(path) -> np.ndarray:
    """(H, W) or (H, W, 3) float32, rows top to bottom; the header's scale sign gives the byte order."""
    with open(path, "rb") as f:
        kind = f.readline().strip()
        if kind not in (b"Pf", b"PF"):
            raise DataError(f"{path}: not a PFM file (header {kind[:8]!r})")
        dims = f.readline().split()
        scale_line = f.readline().split()
        try:
            width, height = int(dims[0]), int(dims[1])
            scale = float(scale_line[0])
        except (IndexError, ValueError):
            raise DataError(f"{path}: malformed PFM header") from None
        channels = 3 if kind == b"PF" else 1
        data = np.frombuffer(f.read(), dtype="<f4" if scale < 0 else ">f4")
    if data.size != width * height * channels:
        raise DataError(f"{path}: PFM holds {data.size} values, header says {width}x{height}x{channels}")
    data = data.reshape(height, width, channels) if channels == 3 else data.reshape(height, width)
    return np.ascontiguousarray(data[::-1].astype(np.float32))


def write_pfm(path, data: np.ndarray, *, little_endian: bool = True) -> None:
    data = np.asarray(data, dtype=np.float32)
    if data.ndim not in (2, 3) or (data.ndim == 3 and data.shape[2] != 3):
        raise DataError(f"{path}: PFM holds (H, W) or (H, W, 3) arrays, got {data.shape}")
    kind = b"PF" if data.ndim == 3 else b"Pf"
    order = "<f4" if little_endian else ">f4"
    with open(path, "wb") as f:
        f.write(kind + b"\n" + f"{data.shape[1]} {data.shape[0]}\n".encode())
        f.write(b"-1.0\n" if little_endian else b"1.0\n")
        f.write(np.ascontiguousarray(data[::-1]).astype(order).tobytes())


def read_kitti_png(path) -> tuple[np.ndarray, np.ndarray]:
    """KITTI 16-bit disparity PNG: disparity = value / 256, 0 = unknown."""
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise DataError(f"{path}: not a readable image")
    if raw.dtype != np.uint16 or raw.ndim != 2:
        raise DataError(f"{path}: not a 16-bit single-channel PNG (KITTI disparity), got {raw.dtype} {raw.shape}")
    return _with_unknown(raw.astype(np.float32) / 256.0, raw > 0)


def write_kitti_png(path, disp: np.ndarray) -> None:
    """nan and values <= 0 are written as 0 = unknown."""
    disp = np.nan_to_num(np.asarray(disp, dtype=np.float64), nan=0.0)
    raw = np.clip(np.round(disp * 256.0), 0, 65535).astype(np.uint16)
    if not cv2.imwrite(str(path), raw):
        raise DataError(f"{path}: could not write")


def read_disparity(path, fmt: str, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(disparity float32 with nan where unknown, valid bool) for fmt in kitti, png, pfm, npy.

    png: value / scale with 0 = unknown (Middlebury 2001-2006: /16 tsukuba, /8 venus, /4 2003, /3 2005-6 third size).
    pfm, npy: inf and nan are unknown.
    """
    if not Path(path).is_file():
        raise DataError(f"{path}: no such disparity file")
    if fmt == "kitti":
        return read_kitti_png(path)
    if fmt == "png":
        raw = read_grey(path)
        return _with_unknown(raw.astype(np.float32) / np.float32(scale), raw > 0)
    if fmt in ("pfm", "npy"):
        disp = read_pfm(path) if fmt == "pfm" else np.load(path).astype(np.float32)
        if disp.ndim == 3:
            disp = disp[:, :, 0]
        if disp.ndim != 2:
            raise DataError(f"{path}: disparity must be (H, W), got {disp.shape}")
        disp = disp / np.float32(scale)
        return _with_unknown(disp, np.isfinite(disp))
    raise DataError(f"{path}: unknown disparity format {fmt!r} (kitti, png, pfm, npy)")


def disparity_format(path) -> str:
    suffix = Path(path).suffix.lower()
    formats = {".pfm": "pfm", ".npy": "npy", ".png": "kitti", ".pgm": "png"}
    if suffix not in formats:
        raise DataError(f"{path}: cannot tell the disparity format from {suffix!r}; give gt_format")
    return formats[suffix]


def check_size(array: np.ndarray, shape: tuple[int, int], path, what: str = "disparity") -> None:
    if array.shape[:2] != tuple(shape[:2]):
        raise DataError(f"{path}: {what} is {array.shape[1]}x{array.shape[0]}, "
                        f"the images are {shape[1]}x{shape[0]}")


def read_calib(path, keys=()) -> dict[str, np.ndarray]:
    """'key: numbers' or 'key=numbers' lines (KITTI, Middlebury); non-numeric lines are skipped."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such calibration file")
    calib = {}
    for line in path.read_text().splitlines():
        key, sep, value = line.partition(":") if ":" in line else line.partition("=")
        if not sep:
            continue
        try:
            numbers = [float(v) for v in re.split(r"[\s;\[\]]+", value) if v]
        except ValueError:
            continue
        if numbers:
            calib[key.strip()] = np.array(numbers, dtype=np.float64)
    missing = [k for k in keys if k not in calib]
    if missing:
        raise DataError(f"{path}: calibration lacks {', '.join(missing)}")
    return calib


def calib_matrix(calib: dict, key: str, shape: tuple, path) -> np.ndarray:
    if calib[key].size != int(np.prod(shape)):
        raise DataError(f"{path}: {key} has {calib[key].size} values, expected {int(np.prod(shape))}")
    return calib[key].reshape(shape)


def _with_unknown(disp: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    disp = np.where(valid, disp, np.nan).astype(np.float32)
    return disp, valid.astype(bool)
