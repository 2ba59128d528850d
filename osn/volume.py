"""Feature volume (§3.3): each feature concatenated with the other view's feature at every disparity 0..D."""
from __future__ import annotations

import torch
import torch.nn.functional as F


def feature_volume(reference: torch.Tensor, other: torch.Tensor, levels: int) -> torch.Tensor:
    """(B, F, H, W) x2 -> (B, 2F, levels, H, W); level d pairs reference(x) with other(x - d).

    With the left features as reference this is the left-to-right volume (x_R = x_L - d). The right-to-left
    volume (right(x) with left(x + d)) is the same function on both maps mirrored left-right, and its result
    mirrored back. Positions outside the other image are zero. One unfold (shift_levels), no loop over d.
    """
    assert reference.shape == other.shape, f"feature shapes differ: {reference.shape} vs {other.shape}"
    return torch.cat([reference.unsqueeze(2).expand(-1, -1, levels, -1, -1), shift_levels(other, levels)], dim=1)


def group_correlation(reference: torch.Tensor, other: torch.Tensor, levels: int, groups: int) -> torch.Tensor:
    """(B, F, H, W) x2 -> (B, groups, levels, H, W): at level d, the mean over each group of F/groups channels of
    reference(x) * other(x - d) (GwcNet's group-wise correlation; DispNetC's with one group), zero where x - d < 0.
    A product of the two views' features, which the concatenated volume's first 3D conv, linear in each, cannot
    form: with the Feature-Net's unit-RMS features it peaks where they agree."""
    b, f, h, w = reference.shape
    assert f % groups == 0, f"{f} features do not split into {groups} groups"
    product = reference.unsqueeze(2) * shift_levels(other, levels)                 # (B, F, levels, H, W)
    return product.view(b, groups, f // groups, levels, h, w).mean(2)


def soft_argmin(cost: torch.Tensor) -> torch.Tensor:
    """(B, D+1, H, W) matching cost -> (B, 1, H, W) disparity: delta = sum_d d * softmax(-c)_d (§3.4)."""
    d = torch.arange(cost.shape[1], device=cost.device, dtype=cost.dtype).view(1, -1, 1, 1)
    return (torch.softmax(-cost, dim=1) * d).sum(dim=1, keepdim=True)


def shift_levels(t: torch.Tensor, levels: int, *, origin: int = 0, width: int | None = None) -> torch.Tensor:
    """(B, C, H, N) map whose column j holds x = origin + j -> (B, C, levels, H, width): level d at column x is
    t(x - d), zero where x - d < origin. One unfold of the padded map, no loop over d."""
    width = t.shape[3] + origin if width is None else width
    windows = F.pad(t, (levels - 1, 0)).unfold(3, width, 1)   # window k, column x: t(x - (levels - 1 - k + origin))
    return windows[:, :, :, -origin: levels - origin].flip(3).permute(0, 1, 3, 2, 4)


def volume_conv(reference: torch.Tensor, other: torch.Tensor, levels: int, conv: torch.nn.Conv3d, *,
                fused: bool = True) -> torch.Tensor:
    """conv(feature_volume(reference, other, levels)) for a 3x3x3 `conv` with padding 1, without building the volume.

    The volume is linear in its two halves, so its 3D conv splits into 2D convs of the two feature maps, one per
    disparity tap o in {-1, 0, +1}: the reference half does not depend on d (its three taps add up, except at the
    first and last level, where the padding along d drops one), and the other half's tap o at level d is the
    other map's 2D conv shifted by d + o. That is six 2D convs and a shift-and-add of the (B, C_out, levels, H, W)
    output instead of the (B, 2F, levels, H, W) volume and its 3D conv, the largest single cost of the step.
    Exact up to float rounding: the last column, where the volume's zero padding at x = W and the shifted map's
    differ, is recomputed by the reference conv on a two-column slice of the volume. `fused=False` is the
    reference.
    """
    if not fused:
        return conv(feature_volume(reference, other, levels))
    assert conv.kernel_size == (3, 3, 3) and conv.padding == (1, 1, 1) and conv.stride == (1, 1, 1), conv
    b, f, h, w = reference.shape
    cout = conv.out_channels
    weight = conv.weight.permute(2, 0, 1, 3, 4).reshape(3 * cout, 2 * f, 3, 3)     # rows: tap o = -1, 0, +1
    bias = 0 if conv.bias is None else conv.bias.view(1, cout, 1, 1)
    r = F.conv2d(reference, weight[:, :f], padding=1).view(b, 3, cout, h, w)
    # g[o] at column i is the other map's tap-o conv at x = i - 3 (zero for x < -1); its level d + o part of the
    # output at level d, column x, is g[o](x - d - o)
    g = F.pad(F.conv2d(F.pad(other, (1, 0)), weight[:, f:], padding=1), (2, 1)).view(b, 3, cout, h, w + 4)
    parts = [r[:, 1] + g[:, 1, ..., 3:w + 3] + bias]                                  # level 0: taps 0, +1
    if levels > 1:
        parts[0] = parts[0] + r[:, 2] + g[:, 2, ..., 2:w + 2]
    if levels > 2:  # levels 1 .. levels-2: all three taps; g summed at column z = x - d (z from -2), then shifted
        combined = g[:, 0, ..., 2:] + g[:, 1, ..., 1:w + 3] + g[:, 2, ..., :w + 2]
        parts.append(shift_levels(combined, levels - 2, origin=-1, width=w) + (r.sum(1) + bias).unsqueeze(2))
    if levels > 1:  # last level: taps -1, 0, read at x - (levels - 1) + 1 and x - (levels - 1)
        last = g[:, 0, ..., 2:] + g[:, 1, ..., 1:w + 3]                             # column z = x - (levels-1), from -2
        parts.append((F.pad(last, (levels - 3, 0))[..., :w] + r[:, 0] + r[:, 1] + bias).unsqueeze(2))
    out = torch.cat([parts[0].unsqueeze(2), *parts[1:]], 2)
    d = torch.arange(levels, device=reference.device)
    cols = (w - 2 + torch.arange(2, device=d.device)).view(1, 2) - d.view(-1, 1)   # (levels, 2): x - d
    shifted = other[..., cols.clamp_min(0)] * (cols >= 0).to(other.dtype)          # (B, F, H, levels, 2)
    edge = torch.cat([reference[..., -2:].unsqueeze(2).expand(-1, -1, levels, -1, -1),
                      shifted.permute(0, 1, 3, 2, 4)], 1)
    out[..., -1:] = conv(edge)[..., -1:]
    return out
