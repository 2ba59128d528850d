"""The map's weighted median (osn.median): it is the definition's, computed directly, and it moves a map's edges to
the image's while leaving a map that follows the image's regions as it is."""
import math

import numpy as np

from osn.data.frame import to_tensor
from osn.median import SIGMA_COLOR, SIGMA_SPACE, weighted_median


def direct(disp, image, radius):
    """The weighted median as its docstring defines it, one pixel at a time."""
    h, w = disp.shape
    out = np.empty_like(disp)
    for y in range(h):
        for x in range(w):
            values, weights = [], []
            for v in range(max(0, y - radius), min(h, y + radius + 1)):
                for u in range(max(0, x - radius), min(w, x + radius + 1)):
                    colour = float(((image[v, u] - image[y, x]) ** 2).sum())
                    values.append(disp[v, u])
                    weights.append(math.exp(-((v - y) ** 2 + (u - x) ** 2) / SIGMA_SPACE ** 2
                                            - colour / SIGMA_COLOR ** 2))
            order = np.argsort(values, kind="stable")
            cumulative = np.cumsum(np.asarray(weights)[order])
            out[y, x] = np.asarray(values)[order][np.searchsorted(cumulative, 0.5 * cumulative[-1])]
    return out


def tensor(image):
    return to_tensor(image, *image.shape[:2], "cpu")                   # the image as the network's input, unresized


def test_the_weighted_median_is_the_definitions_at_every_pixel_the_border_included():
    rng = np.random.default_rng(0)
    disp = rng.uniform(0, 20, (14, 17)).astype(np.float32)
    disp[:, 5:9] = 7.0                                                  # ties
    image = rng.uniform(0, 1, (14, 17, 3)).astype(np.float32)
    assert np.array_equal(weighted_median(disp, tensor(image), radius=4), direct(disp, image, 4))
    few = rng.integers(-3, 3, (14, 17)).astype(np.float32) / 2          # negatives, and many ties of each value
    flat = np.zeros_like(image)
    assert np.array_equal(weighted_median(few, tensor(flat), radius=4), direct(few, flat, 4))


def test_the_median_of_some_pixels_is_the_whole_maps_there_and_leaves_the_others():
    rng = np.random.default_rng(1)
    disp = rng.uniform(0, 20, (30, 40)).astype(np.float32)
    image = tensor(rng.uniform(0, 1, (30, 40, 3)))
    where = rng.random((30, 40)) < 0.2
    some, every = weighted_median(disp, image, where=where), weighted_median(disp, image)
    assert np.array_equal(some[where], every[where]) and np.array_equal(some[~where], disp[~where])
    assert not np.array_equal(every[where], disp[where])


def test_a_maps_edge_moves_to_the_images_edge_and_a_map_of_the_images_regions_stays():
    image = np.zeros((40, 60, 3), np.float32)
    image[:, 30:] = 1.0                                                 # a dark and a bright region, edge at x = 30
    sharp = np.where(np.arange(60) < 30, 4.0, 12.0).astype(np.float32)[None].repeat(40, 0)
    blurred = sharp.copy()
    blurred[:, 20:32] = np.linspace(4, 12, 12)                          # the map's edge spread, centred at x = 25.5
    out = weighted_median(blurred, tensor(image), radius=19)
    assert (out[:, :30] < 8).all() and (out[:, 30:] > 8).all()       # each side of the image's edge takes its own
    assert (np.abs(out - sharp) <= np.abs(blurred - sharp)).all()
    assert np.array_equal(weighted_median(sharp, tensor(image), radius=19), sharp)
    # without colour the edge stays the map's own
    flat = weighted_median(blurred, tensor(np.zeros_like(image)), radius=19)
    assert (flat[:, 26:30] > 8).all()
