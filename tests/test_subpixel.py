"""The map's sub-pixel step (osn.subpixel): it finds a disparity between the candidates, moves no further than its
radius, and runs at the frame's size with its radius and window in px of the input."""
import cv2
import numpy as np
import torch

from osn import Config
from osn.loss import LossWeights
from osn.metrics import to_resolution
from osn.subpixel import GuidedMean, box, step_map, subpixel_step

W = LossWeights.of(Config())


def pair(disparity: float, height: int = 48, width: int = 96):
    """A smooth random texture seen at a constant disparity: left(x) = right(x - disparity), both (1, 3, H, W)."""
    noise = np.random.default_rng(0).random((height, width + 16, 3)).astype(np.float32)
    texture = cv2.GaussianBlur(noise, (0, 0), 1.5)
    texture = (texture - texture.min()) / np.ptp(texture)
    xs = np.arange(width, dtype=np.float32)[None].repeat(height, 0)
    ys = np.arange(height, dtype=np.float32)[:, None].repeat(width, 1)
    left = cv2.remap(texture, xs + 8, ys, cv2.INTER_LINEAR)
    right = cv2.remap(texture, xs + 8 + disparity, ys, cv2.INTER_LINEAR)
    return [torch.from_numpy(a).permute(2, 0, 1)[None] for a in (left, right)]


def test_the_step_finds_a_disparity_between_the_candidates_from_either_side():
    left, right = pair(5.3)
    inner = (slice(8, -8), slice(16, -8))                       # away from the borders and the warp's edge
    for start in (5.0, 5.6, 4.7):
        moved = subpixel_step(np.full((48, 96), start, np.float32), left, right, radius=1.0, w=W)
        error = np.abs(moved[inner] - 5.3)                      # it was 0.3 or 0.6 px off everywhere
        assert error.mean() < 0.04 and error.max() < 0.1, start


def test_the_step_moves_no_further_than_its_radius_and_leaves_a_minimum_beyond_it():
    left, right = pair(5.3)
    start = np.full((48, 96), 8.3, np.float32)                  # 3 px off: the minimum is the search's end
    moved = subpixel_step(start, left, right, radius=1.0, w=W)
    assert np.abs(moved - start).max() <= 1.0 + 1e-6
    assert np.mean(moved == start) > 0.95


def test_the_step_at_the_frames_size_takes_its_radius_and_window_in_px_of_the_input_and_at_most_1_the_inputs():
    """A frame twice the input's size. most 2: the map comes back at the frame's size, found to 0.15 px from 1.5
    frame px off (within the radius, 1 input px = 2 frame px; a radius in frame px leaves it 1.5 px off), the data
    term averaged over the same part of the scene (a window of 21 frame px, not 11). most 1: the step at the input's
    size on the input's views, the frame's unused."""
    left, right = pair(5.3)                                                 # the frame, (1, 3, 48, 96)
    views = [v[0].permute(1, 2, 0).numpy() for v in (left, right)]
    inputs = [torch.nn.functional.interpolate(v, size=(24, 48), mode="area") for v in (left, right)]
    inner = (slice(8, -8), slice(16, -8))
    for start in (3.8, 6.8):                                                # frame px; half that at the input
        disp = np.full((24, 48), start / 2, np.float32)
        moved = step_map(disp, inputs, views, radius=1.0, most=2.0, w=W)
        assert moved.shape == (48, 96)
        error = np.abs(moved[inner] - 5.3)
        assert error.mean() < 0.08 and error.max() < 0.15, start     # candidates 2/3 frame px apart
        frame_disp = to_resolution(disp, (48, 96))
        assert np.array_equal(moved, subpixel_step(frame_disp, left, right, radius=2.0, w=W, window=21))
        assert not np.array_equal(moved, subpixel_step(frame_disp, left, right, radius=2.0, w=W))
        kept = step_map(disp, inputs, [v * 0 for v in views], radius=1.0, most=1.0, w=W)
        assert np.array_equal(kept, subpixel_step(disp, *inputs, radius=1.0, w=W))


def test_the_guided_mean_keeps_a_constant_and_an_edge_of_the_guide_that_a_box_blurs():
    """osn.subpixel.GuidedMean (He et al.'s colour guided filter, FCVF's aggregation): a constant input comes back
    as it is; an input that steps where the guide steps keeps its step, where the box's mean ramps over the window;
    and it is linear in the input (the guide's statistics are made once for all of them)."""
    guide = torch.zeros(1, 3, 40, 50)
    guide[..., 25:] = torch.tensor([0.2, 0.4, 1.0])[:, None, None]
    guide[..., :25] = torch.tensor([1.0, 0.4, 0.2])[:, None, None]
    mean = GuidedMean(guide, 4)
    assert torch.allclose(mean(torch.full((1, 1, 40, 50), 3.0)), torch.tensor(3.0), atol=1e-4)
    step = (torch.arange(50) >= 25).float().expand(1, 1, 40, 50)
    assert (mean(step) - step).abs().max() < 0.01
    assert (box(step, 4) - step).abs().max() > 0.4
    a, b = torch.rand(2, 1, 1, 40, 50, generator=torch.Generator().manual_seed(0))
    assert torch.allclose(mean(a + 2 * b), mean(a) + 2 * mean(b), atol=1e-4)


def test_the_guided_step_finds_a_disparity_between_the_candidates_as_the_box_does():
    left, right = pair(5.3)
    inner = (slice(8, -8), slice(16, -8))
    for start in (5.0, 5.6, 4.7):
        moved = subpixel_step(np.full((48, 96), start, np.float32), left, right, radius=1.0, w=W, guided=True)
        error = np.abs(moved[inner] - 5.3)
        assert error.mean() < 0.04 and error.max() < 0.1, start
