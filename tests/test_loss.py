"""The loss terms behave as §4.2 says: zero warping error at the true disparity, zero smoothness on a plane."""
import numpy as np
import torch

from osn import Config
import pytest

from osn.loss import (LossWeights, census_distance, data_term, matching_cost, self_supervised_loss, smoothness_term,
                      view_loss)
from osn.warp import warp


def shifted_pair(d=5, h=24, w=48, seed=0):
    """A smooth random texture and the same texture seen d px to the left: x_R = x_L - d."""
    rng = np.random.default_rng(seed)
    base = torch.from_numpy(rng.random((1, 3, h // 2, (w + d) // 2 + 1)).astype(np.float32))
    base = torch.nn.functional.interpolate(base, scale_factor=2, mode="bilinear", align_corners=False)
    return base[..., :w], base[..., d: d + w]


def test_warp_with_true_disparity_rebuilds_the_left_view():
    left, right = shifted_pair(d=5)
    recon, inside = warp(right, torch.full((1, 1, 24, 48), 5.0), sign=-1)
    assert torch.allclose(recon[..., 5:], left[..., 5:], atol=1e-5)
    assert torch.all(inside[..., :5] == 0) and torch.all(inside[..., 5:] == 1)


@pytest.mark.parametrize("census", [0.0, 0.5])
def test_data_term_is_near_zero_at_the_true_disparity_and_larger_elsewhere(census):
    left, right = shifted_pair(d=5)
    def term(d):
        recon, inside = warp(right, torch.full((1, 1, 24, 48), float(d)), sign=-1)
        return float(data_term(left, recon, inside, census=census))
    assert term(5) < (1e-3 if census == 0 else 5e-3)   # census windows beside the masked strip reach into it
    assert term(3) > 20 * max(term(5), 1e-4) and term(8) > 20 * max(term(5), 1e-4)


def test_census_distance_is_blind_to_gain_and_offset_and_sees_a_faint_shifted_texture():
    """The census term's point: a texture at a tenth of its contrast is about as far from its shifted copy as at full
    contrast, where the L1 distance shrinks tenfold; a change of gain and offset alone costs (almost) nothing."""
    left, right = shifted_pair(d=5)
    recon, _ = warp(right, torch.full((1, 1, 24, 48), 3.0), sign=-1)       # 2 px off
    assert float(census_distance(left, 0.5 * left + 0.2).mean()) < 0.05
    faint = lambda t: 0.5 + 0.1 * (t - 0.5)                                 # noqa: E731
    strong, weak = (float(census_distance(f(left), f(recon))[..., 8:].mean()) for f in (lambda t: t, faint))
    assert strong > 0.2 and weak > 0.8 * strong
    assert float((faint(left) - faint(recon)).abs().mean()) < 0.15 * float((left - recon).abs().mean())


def test_census_distance_gradient_is_the_derivative_of_its_value():
    """Its backward is written by hand (one loop over the window, osn.loss._CensusDistance): check it against finite
    differences, for both images, on a patch smaller than the window so the replicate padding is crossed too."""
    a, b = (torch.rand(1, 3, 4, 5, dtype=torch.float64, requires_grad=True) for _ in range(2))
    assert torch.autograd.gradcheck(census_distance, (a, b))


def test_smoothness_is_zero_on_a_plane_and_positive_on_a_step():
    image = torch.rand(1, 3, 16, 20)
    ys, xs = torch.meshgrid(torch.arange(16.0), torch.arange(20.0), indexing="ij")
    plane = (0.3 * xs - 0.2 * ys + 4)[None, None]
    assert float(smoothness_term(plane, image)) < 1e-6
    step = plane + 5 * (xs > 10).float()[None, None]
    assert float(smoothness_term(step, image)) > 0.1


def test_matching_cost_is_lowest_at_the_true_disparity():
    left, right = shifted_pair(d=6)
    cost = matching_cost(left, right, 12)
    assert (cost[0, :, :, 12:].argmin(0) == 6).float().mean() > 0.95


def test_self_supervised_loss_prefers_the_true_disparity():
    left, right = shifted_pair(d=5)
    def loss(d):
        disp = torch.full((1, 1, 24, 48), float(d))
        cost = (torch.arange(9.0).view(1, 9, 1, 1) - d).abs().expand(1, 9, 24, 48) * 10
        out = {"disp_left": disp, "disp_right": disp, "cost": cost}
        value, parts = self_supervised_loss(left, right, out, LossWeights.of(Config(scale=1)))   # scale 1: level = px
        assert set(parts) == {"data", "reg", "prior"}
        return float(value)
    assert loss(5) < loss(2) and loss(5) < loss(8)


def test_both_views_in_one_batch_give_the_mean_of_the_two_view_losses():
    """self_supervised_loss computes the left and the right view's terms as one batch of two; that is the mean of
    the two computed one at a time."""
    left, right = shifted_pair(d=5)
    dl, dr = torch.full((1, 1, 24, 48), 4.5), torch.rand(1, 1, 24, 48) * 6
    w = LossWeights.of(Config(matching_prior=0))
    _, parts = self_supervised_loss(left, right, {"disp_left": dl, "disp_right": dr}, w)
    one_at_a_time = (view_loss(left, right, dl, sign=-1, w=w) + view_loss(right, left, dr, sign=1, w=w)) / 2
    assert parts["data"] == pytest.approx(float(one_at_a_time), rel=1e-6)
    assert parts["reg"] == pytest.approx(float(smoothness_term(dl, left) + smoothness_term(dr, right)) / 2, rel=1e-6)


def test_matching_cost_equals_its_definition_pixel_by_pixel():
    rng = np.random.default_rng(1)
    left, right = (torch.from_numpy(rng.random((1, 3, 6, 9)).astype(np.float32)) for _ in range(2))
    levels = 4
    l, r = left[0].numpy(), right[0].numpy()
    gl, gr = (np.pad(np.diff(t, axis=2), ((0, 0), (0, 0), (0, 1))) for t in (l, r))
    raw = np.zeros((levels, 6, 9))
    for d in range(levels):
        for x in range(9):
            if x >= d:
                raw[d, :, x] = (np.abs(l[:, :, x] - r[:, :, x - d]) + np.abs(gl[:, :, x] - gr[:, :, x - d])).mean(0)
    for x in range(9):  # outside the image: the mean over the levels inside
        raw[x + 1:, :, x] = raw[: x + 1, :, x].mean(0)
    pooled = torch.nn.functional.avg_pool2d(torch.from_numpy(raw)[None], 5, 1, 2, count_include_pad=False)[0]
    assert torch.allclose(matching_cost(left, right, levels)[0].double(), pooled, atol=1e-6)


def test_faded_pyramid_keeps_only_its_fine_levels():
    left, right = shifted_pair(d=5)
    disp = torch.rand(1, 1, 24, 48) * 8
    cfg = Config(loss_scales=3, loss_scales_kept=1)
    def loss(c, f=1.0):
        return float(view_loss(left, right, disp, sign=-1, w=LossWeights.of(c), fade=f))
    full, faded = loss(cfg, 1.0), loss(cfg, 0.0)
    assert full == pytest.approx(loss(cfg.replace(loss_scales_kept=3)))
    assert faded == pytest.approx(loss(cfg.replace(loss_scales=1)))
    assert faded != pytest.approx(full)
    with pytest.raises(ValueError, match="at least 1 level"):
        Config(loss_scales_kept=0)
