"""The self-supervised loss (§4.2) as pure functions of tensors: Loss = L_data + mu * L_reg.

Images are (B, 3, H, W) in [0, 1]; disparities (B, 1, H, W) in px, left disparity d_L: x_R = x_L - d_L,
right disparity d_R: x_L = x_R + d_R.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from .warp import warp


@dataclass(frozen=True)
class LossWeights:
    """What the loss takes of a config (osn.config.Config's fields of the same names; LossWeights.of(cfg))."""
    mu: float                  # the smoothness term's weight
    lambda1: float             # SSIM's
    lambda2: float             # L1 + gradient's
    census: float              # the census distance's
    loss_scales: int           # the pyramid's levels
    loss_scales_kept: int      # those that do not fade
    matching_prior: float      # the matching prior's weight (it fades)
    prior_temperature: float   # its temperature
    scale: int                 # the cost volume's step in px (the prior compares the volume's levels)

    @classmethod
    def of(cls, cfg) -> "LossWeights":
        return cls(**{f.name: getattr(cfg, f.name) for f in dataclasses.fields(cls)})

def ssim(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Per-pixel SSIM (Wang et al. 2004) over 3x3 windows, as in monodepth."""
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    mx, my, sx, sy, sxy = F.avg_pool2d(torch.cat([x, y, x * x, y * y, x * y], 1), 3, 1, 1,
                                       count_include_pad=False).chunk(5, dim=1)
    sx, sy, sxy = sx - mx ** 2, sy - my ** 2, sxy - mx * my
    return ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx ** 2 + my ** 2 + c1) * (sx + sy + c2))


def gradients(t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Forward differences along u (x) and v (y), zero-padded to the input size."""
    du = F.pad(t[..., :, 1:] - t[..., :, :-1], (0, 1, 0, 0))
    dv = F.pad(t[..., 1:, :] - t[..., :-1, :], (0, 0, 0, 1))
    return du, dv


def second_derivatives(t: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Central second differences along u and v, zero at the border."""
    d2u = F.pad(t[..., :, 2:] - 2 * t[..., :, 1:-1] + t[..., :, :-2], (1, 1, 0, 0))
    d2v = F.pad(t[..., 2:, :] - 2 * t[..., 1:-1, :] + t[..., :-2, :], (0, 0, 1, 1))
    return d2u, d2v


def masked_mean(t: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """The mean of t over the mask of each batch element, averaged over the batch."""
    dims = tuple(range(1, t.dim()))
    return ((t * mask).sum(dims) / mask.expand_as(t).sum(dims).clamp_min(1.0)).mean()


def _soft_sign(x: torch.Tensor) -> torch.Tensor:
    return x / torch.sqrt(0.81 + x * x)


class _CensusDistance(torch.autograd.Function):
    """census_distance on the two padded grey images, forward and backward each one loop over the window's offsets:
    every tensor of the loop is one (B, 1, H, W) slice that stays in cache, where the window's (B, (2r+1)^2, H, W)
    stack would not, which makes it several times faster than autograd through an unfold."""

    @staticmethod
    def forward(ctx, ga: torch.Tensor, gb: torch.Tensor, radius: int) -> torch.Tensor:
        ctx.save_for_backward(ga, gb)
        ctx.radius = radius
        total = 0.0
        for (xa, xb), _ in _census_offsets(ga, gb, radius):
            y = (_soft_sign(xb) - _soft_sign(xa)) ** 2
            total = total + y / (0.1 + y)
        return total / (2 * radius + 1) ** 2

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor | None, torch.Tensor | None, None]:
        ga, gb = ctx.saved_tensors
        r = ctx.radius
        h, w = grad.shape[-2:]
        grads = [torch.zeros_like(g) if need else None for g, need in zip((ga, gb), ctx.needs_input_grad)]
        grad = grad / (2 * r + 1) ** 2
        for (xa, xb), (dy, dx) in _census_offsets(ga, gb, r):
            y = _soft_sign(xb) - _soft_sign(xa)
            dr = grad * 0.2 * y / (0.1 + y * y) ** 2                       # d/dy of y^2 / (0.1 + y^2)
            for g, x, sign in zip(grads, (xa, xb), (-1.0, 1.0)):
                if g is not None:                               # d soft_sign(x) / dx = 0.81 / (0.81 + x^2)^1.5
                    t = sign * dr * 0.81 / (0.81 + x * x) ** 1.5
                    g[..., dy:dy + h, dx:dx + w] += t
                    g[..., r:r + h, r:r + w] -= t
        return grads[0], grads[1], None


def _census_offsets(ga: torch.Tensor, gb: torch.Tensor, radius: int):
    """For each offset of the window but its centre: both padded images' differences, neighbour minus centre."""
    h, w = ga.shape[-2] - 2 * radius, ga.shape[-1] - 2 * radius
    ca, cb = ga[..., radius:radius + h, radius:radius + w], gb[..., radius:radius + h, radius:radius + w]
    for dy in range(2 * radius + 1):
        for dx in range(2 * radius + 1):
            if dy != radius or dx != radius:
                yield (ga[..., dy:dy + h, dx:dx + w] - ca, gb[..., dy:dy + h, dx:dx + w] - cb), (dy, dx)


def census_distance(a: torch.Tensor, b: torch.Tensor, radius: int = 3) -> torch.Tensor:
    """(B, 3, H, W) x2 in [0, 1] -> (B, 1, H, W): UnFlow's soft census distance (Meister et al. 2018, after Zabih and
    Woodfill 1994). Each pixel's census is its grey-level differences (0-255) to every pixel of its (2r+1)^2 window,
    squashed to about their sign by x / sqrt(0.81 + x^2): blind to gain and offset, so a faint texture counts about
    as much as a strong one. The distance is the mean over the window of y^2 / (0.1 + y^2), y the difference of the
    two censuses, in [0, 1)."""
    ga, gb = (F.pad(t.mean(1, keepdim=True) * 255, (radius,) * 4, mode="replicate") for t in (a, b))
    return _CensusDistance.apply(ga, gb, radius)


def data_error(image: torch.Tensor, recon: torch.Tensor, *, lambda1: float = 0.8, lambda2: float = 0.1,
               census: float = 0.0) -> torch.Tensor:
    """The data term per pixel, (B, 3, H, W) x2 -> (B, 1, H, W): lambda1 (1 - SSIM)/2 + lambda2 (|I - I'| +
    |grad I - grad I'|), averaged over the channels, plus census x census_distance(I, I') where census > 0 (not the
    paper's)."""
    gi, gr = gradients(image), gradients(recon)
    grad_diff = (gi[0] - gr[0]).abs() + (gi[1] - gr[1]).abs()
    per_pixel = lambda1 * (1 - ssim(image, recon)).clamp(0, 2) / 2 + lambda2 * ((image - recon).abs() + grad_diff)
    per_pixel = per_pixel.mean(1, keepdim=True)
    if census > 0:
        per_pixel = per_pixel + census * census_distance(image, recon)
    return per_pixel


def data_term(image: torch.Tensor, recon: torch.Tensor, mask: torch.Tensor, *, lambda1: float = 0.8,
              lambda2: float = 0.1, census: float = 0.0) -> torch.Tensor:
    """L_data = the mean over mask of data_error(I, I')."""
    return masked_mean(data_error(image, recon, lambda1=lambda1, lambda2=lambda2, census=census), mask)


def smoothness_term(disp: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """L_reg = mean of exp(-|d2_u I|) |d2_u d| + exp(-|d2_v I|) |d2_v d| (second order, edge-aware)."""
    iu, iv = second_derivatives(image)
    du, dv = second_derivatives(disp)
    wu, wv = torch.exp(-iu.abs().mean(1, keepdim=True)), torch.exp(-iv.abs().mean(1, keepdim=True))
    return (wu * du.abs() + wv * dv.abs()).mean()


def matching_cost(reference: torch.Tensor, other: torch.Tensor, levels: int) -> torch.Tensor:
    """(B, 3, H, W) x2 -> (B, levels, H, W): the warping error of every integer disparity d, |I_ref(x) - I_other(x - d)|
    plus the same for the u-gradient, averaged over channels and 5x5 windows. Disparities that leave the image
    get the pixel's mean cost over those that do not, so they neither attract nor repel."""
    b, _, h, w = other.shape
    ref = torch.cat([reference, gradients(reference)[0]], 1)              # (B, 6, H, W): intensity, u-gradient
    oth = torch.cat([other, gradients(other)[0]], 1)
    err = reference.new_zeros(b, levels, h, w)
    for d in range(min(levels, w)):  # one level at a time: the (B, 6, levels, H, W) differences would not fit a cache
        err[:, d, :, d:] = (ref[..., d:] - oth[..., : w - d]).abs().sum(1) / reference.shape[1]
    x = torch.arange(w, device=err.device)
    inside = (x.view(1, -1) >= torch.arange(levels, device=err.device).view(-1, 1)).view(1, levels, 1, w)
    fill = err.sum(1, keepdim=True) / (x + 1).clamp_max(levels).to(err.dtype)   # mean over the levels inside
    return F.avg_pool2d(torch.where(inside, err, fill), 5, 1, 2, count_include_pad=False)


def matching_prior_term(cost: torch.Tensor, left: torch.Tensor, right: torch.Tensor, *,
                        temperature: float, step: int) -> torch.Tensor:
    """Cross-entropy from q = softmax(-e / temperature), the distribution that the warping error e_d of each
    integer disparity implies, to the network's p = softmax(-c), weighted per pixel by how decided q is
    (1 - entropy(q) / log(levels): textureless pixels, where q is flat, do not pull). Level k of the cost is
    disparity k * step; q gives each integer disparity's mass to its two nearest levels, linearly, so that
    q's mean disparity is kept.

    Why it is there: the warp of the soft-argmin disparity gives each pixel a gradient that only sees its
    neighbours, and once softmax(-c) is peaked on a wrong disparity that gradient vanishes. From random weights
    the net first learns the one disparity that is best on average (a bias, the same for every pixel), the softmax
    saturates there, and the run stays at one disparity everywhere (random-dot and Middlebury videos
    both do this within a few tens of frames). The cross-entropy's gradient p - q does not vanish when p is wrong.
    """
    with torch.no_grad():
        levels = cost.shape[1]
        err = matching_cost(left, right, (levels - 1) * step + 1)
        q = torch.softmax(-err / temperature, dim=1)
        d = torch.arange(q.shape[1], dtype=q.dtype, device=q.device)
        k = torch.arange(levels, dtype=q.dtype, device=q.device)
        hat = (1 - (d.view(1, -1) - step * k.view(-1, 1)).abs() / step).clamp_min(0)        # (levels, D+1)
        q = torch.einsum("bdhw,kd->bkhw", q, hat)
        decided = 1 + (q * q.clamp_min(1e-12).log()).sum(1) / math.log(levels)
    ce = -(q * torch.log_softmax(-cost, dim=1)).sum(1)
    return (decided * ce).mean()


def pyramid(t: torch.Tensor, levels: int) -> list[torch.Tensor]:
    out = [t]
    for _ in range(levels - 1):
        out.append(F.avg_pool2d(out[-1], 2))
    return out


def view_loss(image: torch.Tensor, other: torch.Tensor, disp: torch.Tensor, *, sign: int | torch.Tensor,
              w: LossWeights, fade: float = 1.0) -> torch.Tensor:
    """Data term of each view in the batch on an image pyramid (the disparity averaged and divided down with the
    images), averaged over the batch; the levels beyond w.loss_scales_kept weigh `fade`, the others 1."""
    levels = w.loss_scales if fade > 0 else min(w.loss_scales, w.loss_scales_kept)   # faded ones not made
    total, weights = 0.0, 0.0
    for k, (img, oth, d) in enumerate(zip(pyramid(image, levels), pyramid(other, levels), pyramid(disp, levels))):
        weight = 1.0 if k < w.loss_scales_kept else fade
        recon, inside = warp(oth, d / 2 ** k, sign=sign)
        total = total + weight * data_term(img, recon, inside, lambda1=w.lambda1, lambda2=w.lambda2, census=w.census)
        weights += weight
    return total / weights


def self_supervised_loss(left: torch.Tensor, right: torch.Tensor, out: dict[str, torch.Tensor], w: LossWeights, *,
                         fade: float = 1.0) -> tuple[torch.Tensor, dict[str, float]]:
    """Loss = L_data + mu L_reg over both views (§4.2), plus the matching prior where w has one.

    `fade` (1 at the first update, 0 once the start-up aids are over; osn.online.fade) weighs the start-up aids: the
    matching prior and the pyramid levels beyond w.loss_scales_kept."""
    dl, dr = out["disp_left"], out["disp_right"]
    b = left.shape[0]
    views, others, disps = torch.cat([left, right]), torch.cat([right, left]), torch.cat([dl, dr])  # one batch
    signs = torch.tensor([-1.0] * b + [1.0] * b, device=left.device).view(-1, 1, 1, 1)
    data = view_loss(views, others, disps, sign=signs, w=w, fade=fade)
    reg = smoothness_term(disps, views)
    loss = data + w.mu * reg
    parts = {"data": data, "reg": reg}
    if w.matching_prior * fade > 0:
        parts["prior"] = matching_prior_term(out["cost"], left, right, temperature=w.prior_temperature, step=w.scale)
        loss = loss + w.matching_prior * fade * parts["prior"]
    return loss, {k: float(v.detach()) for k, v in parts.items()}
