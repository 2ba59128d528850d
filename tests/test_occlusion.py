"""The left-right check and the fill from the background (osn.occlusion) that SGBM's maps get."""
import numpy as np

from osn.occlusion import fill_holes, left_right_check


def test_fill_holes_takes_the_smaller_nearest_valid_neighbour_of_each_row():
    row = np.array([[0, 5, 0, 0, 2, 0]], np.float32)
    assert fill_holes(row).tolist() == [[5, 5, 2, 2, 2, 2]]
    valid = np.array([[True, False, True, True, True, True]])                     # an explicit mask: 0 is valid
    assert fill_holes(row, valid).tolist() == [[0, 0, 0, 0, 2, 0]]


def scene():
    """A foreground slab (d = 8, left columns 20-29) over a background (d = 2), 40 px wide: the exact left and
    right maps, and the left pixels that the right view cannot see (14-19: behind the slab there)."""
    left = np.full((3, 40), 2.0, np.float32)
    left[:, 20:30] = 8
    right = np.full((3, 40), 2.0, np.float32)
    right[:, 12:22] = 8
    occluded = np.zeros((3, 40), bool)
    occluded[:, 14:20] = True
    return left, right, occluded


def test_the_check_confirms_the_pixels_both_views_see():
    left, right, occluded = scene()
    seen = ~occluded
    seen[:, :2] = False                                      # x - d outside the image
    guessed = np.where(occluded, 6.0, left)                  # what a net predicts where the loss cannot see
    for disp in (left, guessed):                             # an occluded pixel is never confirmed, right or wrong
        assert np.array_equal(left_right_check(disp, right), seen)

