"""Invariants of the network's parts: the feature volume, soft-argmin, the cLSTM state, the ablation switches."""
import pytest
import torch

from osn import Config, OpenStereoNet
from osn.volume import feature_volume, group_correlation, soft_argmin, volume_conv

CFG = Config(height=32, width=64, max_disp=16)


def test_feature_volume_shifts_the_other_view_by_exactly_d():
    left, right = torch.randn(1, 3, 4, 10), torch.randn(1, 3, 4, 10)
    vol = feature_volume(left, right, 5)
    assert vol.shape == (1, 6, 5, 4, 10)
    for d in range(5):
        assert torch.equal(vol[:, :3, d], left)
        assert torch.equal(vol[:, 3:, d, :, d:], right[..., : 10 - d])
        assert torch.all(vol[:, 3:, d, :, :d] == 0)


def test_right_to_left_volume_is_the_mirrored_construction():
    left, right = torch.randn(1, 2, 3, 8), torch.randn(1, 2, 3, 8)
    vol = feature_volume(right.flip(3), left.flip(3), 4).flip(4)
    for d in range(4):  # right(x) paired with left(x + d)
        assert torch.equal(vol[:, :2, d], right)
        assert torch.equal(vol[:, 2:, d, :, : 8 - d], left[..., d:])


def test_group_correlation_is_each_groups_mean_product_and_peaks_at_the_views_shift():
    """The other view the reference shifted by 3 px (other(x) = reference(x + 3)), features of unit RMS per pixel:
    level 3 is each group's mean square, 1 on the mean over the groups, and no other level reaches it; every level
    is the explicit mean product of its group, zero where x - d falls off the image."""
    torch.manual_seed(0)
    base = torch.randn(1, 8, 4, 15, dtype=torch.float64)
    base = base * torch.rsqrt(base.pow(2).mean(1, keepdim=True))
    reference, other = base[..., :12], base[..., 3:]
    corr = group_correlation(reference, other, 6, 2)
    assert corr.shape == (1, 2, 6, 4, 12)
    for d in range(6):
        product = (reference[..., d:] * other[..., :12 - d]).view(1, 2, 4, 4, 12 - d).mean(2)
        assert torch.allclose(corr[:, :, d, :, d:], product) and torch.all(corr[:, :, d, :, :d] == 0)
    mean = corr.mean(1)[..., 5:]                                       # columns every level sees
    assert torch.allclose(mean[:, 3], torch.ones_like(mean[:, 3]))
    assert torch.all(mean.argmax(1) == 3)


def test_soft_argmin_is_exact_on_a_one_hot_cost():
    target = torch.randint(0, 9, (1, 1, 5, 7))
    cost = torch.full((1, 9, 5, 7), 100.0).scatter(1, target, 0.0)
    assert torch.allclose(soft_argmin(cost), target.float(), atol=1e-4)


def test_output_shapes_and_range():
    torch.manual_seed(0)
    net = OpenStereoNet(CFG)
    out = net(torch.rand(1, 3, 32, 64), torch.rand(1, 3, 32, 64), max_disp=16)
    assert out["disp_left"].shape == out["disp_right"].shape == (1, 1, 32, 64)
    assert out["cost"].shape == (1, 16 // CFG.scale + 1, 32, 64)   # levels 0, s, ..., 16
    assert 0 <= out["disp_left"].min() and out["disp_left"].max() <= 16


def test_the_map_is_the_soft_argmin_of_the_cost_it_returns():
    torch.manual_seed(0)
    out = OpenStereoNet(CFG)(torch.rand(1, 3, 32, 64), torch.rand(1, 3, 32, 64), max_disp=16)
    assert torch.allclose(out["disp_left"], CFG.scale * soft_argmin(out["cost"]))


def test_clstm_state_is_carried_and_reset_forgets_it():
    torch.manual_seed(0)
    net = OpenStereoNet(CFG).eval()
    left, right = torch.rand(1, 3, 32, 64), torch.rand(1, 3, 32, 64)
    with torch.no_grad():
        first = net(left, right, max_disp=16)["disp_left"]
        second = net(left, right, max_disp=16)["disp_left"]
        net.reset()
        again = net(left, right, max_disp=16)["disp_left"]
    assert not torch.allclose(first, second)
    assert torch.equal(first, again)


def test_without_lstms_there_is_no_state():
    torch.manual_seed(0)
    net = OpenStereoNet(CFG.replace(lstm=False)).eval()
    left, right = torch.rand(1, 3, 32, 64), torch.rand(1, 3, 32, 64)
    with torch.no_grad():
        first, second = (net(left, right, max_disp=16)["disp_left"] for _ in range(2))
    assert torch.equal(first, second)
    assert not any("LSTM" in type(m).__name__ for m in net.modules())
    lstm_params = sum(p.numel() for p in OpenStereoNet(CFG).parameters())
    conv_params = sum(p.numel() for p in net.parameters())
    assert conv_params < lstm_params


def test_fused_volume_conv_equals_the_conv_of_the_built_volume():
    """The fast path's first Match-Net layer (osn.volume.volume_conv) against conv(feature_volume(...)) in float64,
    for level counts 1, 2, 3 and more, and a width smaller than the level count."""
    torch.manual_seed(0)
    for b, f, h, w, levels in [(2, 4, 3, 9, 5), (1, 3, 4, 6, 1), (1, 3, 4, 6, 2), (1, 3, 4, 6, 3), (1, 2, 3, 4, 7)]:
        ref, other = torch.randn(b, f, h, w, dtype=torch.float64), torch.randn(b, f, h, w, dtype=torch.float64)
        conv = torch.nn.Conv3d(2 * f, 3, 3, padding=1).double()
        fast = volume_conv(ref, other, levels, conv)
        reference = volume_conv(ref, other, levels, conv, fused=False)
        assert fast.shape == reference.shape == (b, 3, levels, h, w)
        assert (fast - reference).abs().max() < 1e-12, (b, f, h, w, levels)


@pytest.mark.parametrize("extra", [{}, {"match_norm": True}, {"correlation": 4}])
def test_fast_path_matches_the_reference_path(extra):
    """The whole network, outputs and weight gradients: fast (fused first layer, channels_last_3d) against the
    reference, same weights, float32. Measured relative error: 7e-8 on the disparities, 7e-7 on the cost and 5e-7 on
    the weight gradients."""
    torch.manual_seed(0)
    cfg = Config(height=32, width=64, max_disp=16, **extra)
    nets = [OpenStereoNet(cfg.replace(fast=fast)) for fast in (False, True)]
    nets[1].load_state_dict(nets[0].state_dict())
    left, right = torch.rand(1, 3, 32, 64), torch.rand(1, 3, 32, 64)
    outs, grads = [], []
    for net in nets:
        out = net(left, right, max_disp=16)
        (out["disp_left"].square().mean() + out["disp_right"].mean() + out["cost"].std()).backward()
        outs.append(out)
        grads.append(torch.cat([p.grad.flatten() for p in net.parameters()]))
    for key in ("disp_left", "disp_right", "cost"):
        ref, fast = outs[0][key], outs[1][key]
        assert (fast - ref).norm() / ref.norm() < 1e-5, key
    assert (grads[1] - grads[0]).norm() / grads[0].norm() < 1e-4


def test_convex_upsampler_starts_as_bilinear_and_keeps_a_constant_cost():
    import torch.nn.functional as F
    from osn.network import init_weights
    from osn.upsample import ConvexUpsampler
    torch.manual_seed(0)
    up = ConvexUpsampler(8, 4)
    init_weights(up)
    cost, feats, image = torch.randn(2, 5, 6, 7), torch.randn(2, 8, 6, 7), torch.rand(2, 3, 24, 28)
    bilinear = F.interpolate(cost, size=(24, 28), mode="bilinear", align_corners=False)
    assert (up(cost, feats, image, image) - bilinear).abs().max() < 0.01 * cost.abs().max()   # the 1e-3 weight floor
    with torch.no_grad():
        up.net[2].weight.normal_()               # any weights: each pixel's is a convex combination of its cells
    out = up(cost, feats, image, image)
    assert torch.allclose(up(torch.full_like(cost, 3.0), feats, image, image), torch.full_like(out, 3.0), atol=1e-5)
    assert torch.all(out <= F.max_pool2d(cost, 3, 1, 1).repeat_interleave(4, 2).repeat_interleave(4, 3) + 1e-5)


def test_guided_upsampler_takes_an_edge_pixel_cost_from_the_cell_that_matches_it():
    """A vertical depth edge at x = 27, inside a 4-px cell: the cell of x = 24..27 is mostly the left surface's
    (disparity 12), so bilinear upsampling gives pixel 27, which is the right surface's (4), the left one's, or near
    it. With the guide on, the pixel takes its cost from the cell to its right, whose disparity matches it;
    away from the edge, where every cell around a pixel has the same disparity, the guide changes nothing."""
    from osn.network import init_weights
    from osn.upsample import ConvexUpsampler
    torch.manual_seed(0)
    s, h, w, edge, near, far = 4, 6, 16, 27, 12, 4
    image = torch.rand(1, 3, h * s, w * s)
    other = torch.zeros_like(image)                       # other(x - d(x)) = image(x) on each surface
    x = torch.arange(w * s)
    for d, cols in ((far, x >= edge), (near, x < edge)):  # the near surface last: it occludes
        other[..., (x[cols] - d).clamp_min(0)] = image[..., x[cols]]
    cell_disp = torch.where(torch.arange(w) * s + s / 2 < edge, near, far)            # each cell's majority
    cost = 10 * (torch.arange(5).view(1, -1, 1, 1) - cell_disp.view(1, 1, 1, -1) / s).abs().expand(1, 5, h, w)
    disps = {}
    for guide in (0.0, 20.0):
        up = ConvexUpsampler(8, s, guide=guide)
        init_weights(up)
        disps[guide] = s * soft_argmin(up(cost, torch.randn(1, 8, h, w), image, other))[0, 0, 1:-1]
    assert (disps[20.0][:, edge] - far).abs().median() < 0.5
    assert (disps[0.0][:, edge] - far).abs().median() > 2
    interior = torch.cat([torch.arange(16, 22), torch.arange(36, 44)])
    assert torch.allclose(disps[20.0][:, interior], disps[0.0][:, interior], atol=1e-4)


def test_the_match_norm_makes_the_cost_blind_to_the_scale_of_a_3d_convs_output():
    """With match_norm each Match-Net 3D conv's output is normalized per channel: scaling a conv's weights and bias
    (the first, and one in the encoder) leaves the cost as it was, so that the activations' scale cannot drift into
    the cost's logits (the random-dot test's late climb); without it the cost changes."""
    left, right = torch.rand(1, 3, 32, 64), torch.rand(1, 3, 32, 64)
    change = {}
    for norm in (True, False):
        torch.manual_seed(0)
        net = OpenStereoNet(CFG.replace(match_norm=norm))
        with torch.no_grad():
            before = net(left, right, max_disp=16)["cost"]
            for conv in (net.match_net.first, net.match_net.enc1[0][0]):
                conv.weight.mul_(3.0)
                conv.bias.mul_(3.0)
            net.reset()
            change[norm] = ((net(left, right, max_disp=16)["cost"] - before).norm() / before.norm()).item()
    assert change[True] < 1e-3 and change[False] > 0.1, change
