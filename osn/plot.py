"""Figures for osn. Colour maps first: disparity, and disparity error in the KITTI devkit's scheme."""
from __future__ import annotations

import cv2
import numpy as np

# KITTI devkit (disp_error_image / error_colormap): bins of min(error / 3 px, relative error / 5 %)
ERROR_BINS = np.array([0, 0.0625, 0.125, 0.25, 0.5, 1, 2, 4, 8, 16, np.inf])
ERROR_COLOURS = np.array([[49, 54, 149], [69, 117, 180], [116, 173, 209], [171, 217, 233], [224, 243, 248],
                          [254, 224, 144], [253, 174, 97], [244, 109, 67], [215, 48, 39], [165, 0, 38]], np.uint8)


def colorize_disparity(disp: np.ndarray, vmax: float | None = None) -> np.ndarray:
    """(H, W, 3) uint8 RGB, turbo colour map from 0 to vmax (default: the largest valid value); nan or <= 0 black."""
    import matplotlib

    disp = np.asarray(disp, np.float32)
    known = np.isfinite(disp) & (disp > 0)
    if vmax is None:
        vmax = float(disp[known].max()) if known.any() else 1.0
    rgb = matplotlib.colormaps["turbo"](np.clip(np.nan_to_num(disp) / max(vmax, 1e-6), 0, 1))[..., :3]
    rgb = (rgb * 255).round().astype(np.uint8)
    rgb[~known] = 0
    return rgb


def colorize_error(disp: np.ndarray, gt: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """(H, W, 3) uint8 RGB: blue where right (< 3 px or < 5 %), red where wrong; black without ground truth.
    Dilated by one pixel like the devkit, so that sparse (LIDAR) ground truth stays visible."""
    gt = np.asarray(gt, np.float32)
    valid = np.isfinite(gt) & (gt > 0) if valid is None else valid & np.isfinite(gt)
    error = np.abs(np.nan_to_num(np.asarray(disp, np.float32), nan=np.inf) - np.nan_to_num(gt))
    score = np.minimum(error / 3.0, error / np.maximum(np.abs(np.nan_to_num(gt)), 1e-6) / 0.05)
    index = np.clip(np.searchsorted(ERROR_BINS, score, side="right") - 1, 0, len(ERROR_COLOURS) - 1)
    rgb = ERROR_COLOURS[index]
    rgb[~valid] = 0
    return cv2.dilate(rgb, cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3)))


# --- figures of the experiments (§5); each draws on the axes it is given and returns its artists ---------------------

def running_mean(values, window: int) -> np.ndarray:
    """Centred running mean over `window` frames, ignoring non-finite values (nan where a window has none)."""
    values = np.asarray(values, dtype=float)
    if window <= 1:
        return values
    finite = np.isfinite(values)
    kernel = np.ones(window)
    total = np.convolve(np.where(finite, values, 0.0), kernel, mode="same")
    count = np.convolve(finite.astype(float), kernel, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / count, np.nan)


def colour_map(labels) -> dict:
    """label -> colour: matplotlib's colour cycle in the order given (what curves() gives its labels by default)."""
    import matplotlib

    cycle = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
    return {label: cycle[i % len(cycle)] for i, label in enumerate(labels)}


def curves(series: dict, *, ax, ylabel: str = "", smooth: int = 1, logy: bool = False,
           colors: dict | None = None) -> list:
    """One line per label against the frame index; smooth > 1 draws the running mean over that many frames, with
    the raw values faint behind it. colors: label -> colour (default: matplotlib's cycle in the order given)."""
    colors = colors or colour_map(series)
    artists = []
    for label, values in series.items():
        values = np.asarray(values, dtype=float)
        x = np.arange(len(values))
        if smooth > 1:
            artists += ax.plot(x, values, lw=0.6, alpha=0.25, color=colors[label])
            artists += ax.plot(x, running_mean(values, smooth), lw=1.5, color=colors[label], label=label)
        else:
            artists += ax.plot(x, values, lw=1.2, color=colors[label], label=label)
    ax.set_xlabel("frame")
    ax.set_ylabel(ylabel)
    if logy:
        ax.set_yscale("log")
    if series:
        artists.append(ax.legend(fontsize="small"))
    ax.grid(alpha=0.3)
    return artists


def condition_changes(conditions, *, ax) -> list:
    """A dashed vertical line where the condition changes, and each condition's name at the top of its span."""
    conditions = list(conditions)
    starts = [0] + [i for i in range(1, len(conditions)) if conditions[i] != conditions[i - 1]]
    artists = [ax.axvline(s - 0.5, color="k", ls="--", lw=1) for s in starts[1:]]
    for start, stop in zip(starts, starts[1:] + [len(conditions)]):
        artists.append(ax.text((start + stop - 1) / 2, 0.98, str(conditions[start]), ha="center", va="top",
                               transform=ax.get_xaxis_transform(), fontsize="small"))
    return artists


def relative_error(series: dict, baseline: str, *, ax, smooth: int = 1) -> list:
    """(e_baseline - e) / e_baseline per frame for every other series (Figure 8, right: higher is better), each in
    the colour `curves` gives it when drawing all the series; the baseline is the line at 0."""
    colors = colour_map(series)
    base = np.asarray(series[baseline], dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        relative = {k: running_mean((base - np.asarray(v, float)) / base, smooth)
                    for k, v in series.items() if k != baseline}
    artists = curves(relative, ax=ax, ylabel=f"error relative to {baseline}", colors=colors)
    artists.append(ax.axhline(0, color=colors[baseline], lw=1, label=baseline))
    artists.append(ax.legend(fontsize="small"))
    return artists


def image_row(images: dict, *, axes, vmax: float | None = None, reference: str | None = None) -> list:
    """Each image on its own axis with its title: (H, W, 3) arrays as RGB, (H, W) arrays as disparities (turbo, one
    range shared by all, black where unknown: 0 to vmax, else to the largest finite value of the disparity titled
    `reference`, else of the first one)."""
    disparities = {k: np.asarray(v, np.float32) for k, v in images.items() if np.ndim(v) == 2}
    if vmax is None and disparities:
        first = disparities.get(reference, next(iter(disparities.values())))
        known = first[np.isfinite(first) & (first > 0)]
        vmax = float(known.max()) if known.size else None
    artists = []
    for ax, (title, image) in zip(np.ravel(axes), images.items()):
        rgb = colorize_disparity(image, vmax) if np.ndim(image) == 2 else np.clip(image, 0, 1)
        artists.append(ax.imshow(rgb))
        ax.set_title(title, fontsize="small")
        ax.set_axis_off()
    return artists
