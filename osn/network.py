"""OpenStereoNet (§3): Feature-Net -> cLSTM -> feature volumes -> Match-Net (with its cLSTM) -> soft-argmin."""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .clstm import recurrent
from .config import Config
from .features import FeatureNet
from .loss import warp
from .matchnet import MatchNet
from .volume import soft_argmin


def bilinear_logits(s: int) -> torch.Tensor:
    """(9 * s * s,) logits whose softmax over the 3x3 neighbours gives, for each of the s x s pixels of a cell,
    F.interpolate's bilinear weights (align_corners=False), floored at 1e-3: the convex upsampler's start."""
    u = (torch.arange(s) + 0.5) / s - 0.5                                      # pixel centres, cell units
    w = torch.stack([(-u).clamp_min(0), 1 - u.abs(), u.clamp_min(0)])          # (3 neighbours, s)
    w2 = w.view(3, 1, s, 1) * w.view(1, 3, 1, s)                               # (3, 3, s, s)
    return (w2.reshape(9, s * s) + 1e-3).log().flatten()


class ConvexUpsampler(nn.Module):
    """Upsamples the cost volume by s with, for each full-resolution pixel, its own convex combination of the 3x3
    coarse cells around it (RAFT's upsampler, Teed and Deng 2020), the weights predicted from the coarse features
    and the s x s pixels of the image in each cell. It starts as bilinear upsampling and can learn to take a pixel's
    cost from the cells on its own side of an edge, which a fixed interpolation cannot: that is what keeps the
    foreground from fattening into the background by up to a cell (s px) at every depth edge.

    `guide` > 0 also lowers each cell's logit at a pixel by guide x the warping error there of that cell's own
    disparity (neighbour_errors; the cell's soft-argmin at the network's `radius`): a pixel near an edge takes its
    cost from the cell whose disparity matches it. The image says where an edge may be; the warping error says on
    which side a pixel is, also where the image shows no edge. It can only choose among the cells' disparities: it
    does not help a net that predicts one disparity everywhere (README: random dots). No weights: the term is
    computed, not learned, and needs no gradient."""

    def __init__(self, features: int, scale: int, hidden: int = 64, guide: float = 0.0):
        super().__init__()
        self.s = scale
        self.guide = guide
        self.net = nn.Sequential(nn.Conv2d(features + 3 * scale * scale, hidden, 3, padding=1),
                                 nn.LeakyReLU(0.1, inplace=True), nn.Conv2d(hidden, 9 * scale * scale, 1))
        last = self.net[2]
        last.zero_init, last.keep_bias = True, True
        with torch.no_grad():
            last.bias.copy_(bilinear_logits(scale))

    def forward(self, cost: torch.Tensor, feats: torch.Tensor, image: torch.Tensor,
                other: torch.Tensor, radius: int = 0) -> torch.Tensor:
        # cost (B, L, h, w), feats (B, F, h, w), image and other view (B, 3, h*s, w*s) -> (B, L, h*s, w*s)
        b, levels, h, w = cost.shape
        s = self.s
        logits = self.net(torch.cat([feats, F.pixel_unshuffle(image, s)], 1)).view(b, 9, s * s, h, w)
        if self.guide > 0:
            logits = logits - self.guide * neighbour_errors(cost, image, other, radius=radius)
        weights = torch.softmax(logits, dim=1)
        around = F.unfold(F.pad(cost, (1, 1, 1, 1), mode="replicate"), 3).view(b, levels, 9, h, w)
        up = torch.einsum("bknhw,blkhw->blnhw", weights, around)                 # (B, L, s*s, h, w)
        return F.pixel_shuffle(up.reshape(b, levels * s * s, h, w), s)


@torch.no_grad()
def neighbour_errors(cost: torch.Tensor, image: torch.Tensor, other: torch.Tensor, *, radius: int = 0) -> torch.Tensor:
    """(B, 9, s*s, h, w): at each full-resolution pixel x, the warping error of the disparity d of each of the 3x3
    coarse cells around its own, in the order of ConvexUpsampler.forward: |g(y) - g'(y - d)| averaged over the
    3x3 pixels y around x, g and g' the grey levels of image and other. cost (B, L, h, w), level k at disparity
    s * k; image, other (B, 3, h*s, w*s). The window's pixels are stacked as channels and warped together, so
    that all of them are scored with x's candidates, also where the window reaches into the next cell. A cell's
    disparity is its soft-argmin (over the levels within `radius` of its likeliest, as the network's own)."""
    b, _, h, w = cost.shape
    s = image.shape[2] // h
    disp = s * soft_argmin(cost.float(), radius)                                  # (B, 1, h, w) in px
    cells = F.unfold(F.pad(disp, (1, 1, 1, 1), mode="replicate"), 3).view(b, 9, h, w)
    windows = [F.unfold(F.pad(t.float().mean(1, keepdim=True), (1, 1, 1, 1), mode="replicate"), 3)
               .view(b, 9, h * s, w * s) for t in (image, other)]               # (B, 3x3 window, H, W)
    recon, _ = warp(windows[1], F.interpolate(cells, scale_factor=s), sign=-1)  # all nine cells in one sampling
    recon = recon.view(b, 9, 9, h * s, w * s).transpose(1, 2)                   # (B, cell, window, H, W)
    err = (recon - windows[0].unsqueeze(1)).abs().mean(2)                        # (B, 9 cells, H, W)
    return F.pixel_unshuffle(err, s).view(b, 9, s * s, h, w).to(cost.dtype)


def init_weights(m: nn.Module) -> None:
    """He initialization for the leaky-ReLU convs. PyTorch's default shrinks activations about threefold per layer,
    so that after 30 layers the cost volume is nearly flat (std ~0.003 over d), soft-argmin returns D/2 everywhere
    and the photometric gradient reaching the weights is too small to leave that state."""
    if isinstance(m, (nn.Conv2d, nn.Conv3d, nn.ConvTranspose3d)):
        nn.init.kaiming_normal_(m.weight, a=0.1, nonlinearity="leaky_relu")
        if getattr(m, "zero_init", False):
            nn.init.zeros_(m.weight)
        if m.bias is not None and not getattr(m, "keep_bias", False):
            nn.init.zeros_(m.bias)


class OpenStereoNet(nn.Module):
    """Predicts left and right disparity for one stereo frame; the two cLSTMs carry memory between calls.

    Where the paper is silent: features and volumes are at 1/`scale` resolution, and the cost volume is upsampled
    (ConvexUpsampler, guided by the warping error, or bilinear) to the input's H x W before soft-argmin over its
    own levels, 0, s, 2s, ... (StereoNet's choice), all of them or those near the likeliest (Config.argmin_radius).
    Upsampling it along d too (to D+1 levels, PSMNet's choice) cost 4x the memory and, on Motorcycle at 256x384,
    learned no better (bad-1px after 300 frames 36 % against 32 %). Both volumes go through one Match-Net (shared
    weights) as a batch of two, the right-to-left one mirrored so that it has the same orientation as the
    left-to-right one.
    """

    def __init__(self, cfg: Config):
        super().__init__()
        self.scale, self.radius = cfg.scale, cfg.argmin_radius
        self.fast = cfg.fast    # the fused first Match-Net layer and channels_last_3d; False: the reference path
        self.feature_net = FeatureNet(features=cfg.features, layers=cfg.feature_layers, scale=cfg.scale)
        self.feature_lstm = recurrent(cfg.features, lstm=cfg.lstm, kernel=cfg.lstm_kernel, dims=2)
        self.match_net = MatchNet(features=cfg.features, channels=cfg.match_channels, lstm=cfg.lstm,
                                  lstm_kernel=cfg.lstm_kernel)
        self.upsampler = (ConvexUpsampler(cfg.features, cfg.scale, guide=cfg.upsample_guide)
                          if cfg.upsample == "convex" else None)
        self.apply(init_weights)

    def blocks(self) -> dict[str, list[nn.Module]]:
        """The network in five consecutive parts, input to output, for the one-block-per-frame update (MADNet's
        "portions"): updating a part near the output needs the backward pass through the parts after it only."""
        m = self.match_net
        return {"features": [self.feature_net], "feature lstm": [self.feature_lstm],
                "encoder": [m.first, m.enc0, m.enc1, m.enc2], "bottleneck lstm": [m.lstm],
                "decoder": [m.dec1, m.dec0, m.project] + ([self.upsampler] if self.upsampler else [])}

    def reset(self) -> None:
        """Forget the video so far (clear both cLSTM states); the weights are kept."""
        self.feature_lstm.reset()
        self.match_net.lstm.reset()

    def forward(self, left: torch.Tensor, right: torch.Tensor, *, max_disp: int) -> dict[str, torch.Tensor]:
        """left, right: (1, 3, H, W) in [0, 1]; max_disp: largest disparity in px at this input size.

        Returns disp_left, disp_right (1, 1, H, W) in px, and cost (1, D/s+1, H, W) of the left view.
        """
        b, _, h, w = left.shape
        s = self.scale
        assert h % (4 * s) == 0 and w % (4 * s) == 0, f"input {h}x{w} must be a multiple of {4 * s}"
        feats = self.feature_lstm(self.feature_net(torch.cat([left, right])))   # (2B, F, H/s, W/s)
        fl, fr = feats[:b], feats[b:]
        levels = max_disp // s + 1
        assert max_disp % s == 0, f"max_disp must be a multiple of {s}, got {max_disp}"
        # the left-to-right volume and the mirrored right-to-left one, as a batch of two (never built when fast)
        cost = self.match_net(torch.cat([fl, fr.flip(3)]), torch.cat([fr, fl.flip(3)]), levels,
                              fused=self.fast)                                   # (2B, D/s+1, H/s, W/s)
        if self.upsampler is None:
            cost = F.interpolate(cost, size=(h, w), mode="bilinear", align_corners=False)  # (2B, D/s+1, H, W)
        else:
            cost = self.upsampler(cost, torch.cat([fl, fr.flip(3)]), torch.cat([left, right.flip(3)]),
                                  torch.cat([right, left.flip(3)]), self.radius)
        disp = s * soft_argmin(cost, self.radius)                                # level k is disparity s * k
        return {"disp_left": disp[:b], "disp_right": disp[b:].flip(3), "cost": cost[:b]}
