"""OpenStereoNet (§3): Feature-Net -> cLSTM -> feature volumes -> Match-Net (with its cLSTM) -> soft-argmin."""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .clstm import recurrent
from .config import Config
from .features import FeatureNet
from .matchnet import MatchNet
from .upsample import ConvexUpsampler
from .volume import soft_argmin


# modules chosen by name (nanoGPT's _init_weights): a residual block's last conv and the upsampler's logits start at
# zero weight (each block the identity, Goyal et al. 2017; the upsampler as bilinear); the cLSTM gates and the
# upsampler's logits keep the bias their constructors set (the forget gate open; bilinear_logits)
ZERO_WEIGHT = ("body.1.0", "net.2")
KEEP_BIAS = ("gates", "net.2")


def init_weights(model: nn.Module) -> None:
    """He initialization for the leaky-ReLU convs, in module order. PyTorch's default shrinks activations about
    threefold per layer, so that after 30 layers the cost volume is nearly flat over d, soft-argmin returns D/2
    everywhere and the photometric gradient reaching the weights is too small to leave that state."""
    def named(name: str, suffixes) -> bool:
        return any(name == s or name.endswith("." + s) for s in suffixes)

    for name, m in model.named_modules():
        if isinstance(m, (nn.Conv2d, nn.Conv3d, nn.ConvTranspose3d)):
            nn.init.kaiming_normal_(m.weight, a=0.1, nonlinearity="leaky_relu")
            if named(name, ZERO_WEIGHT):
                nn.init.zeros_(m.weight)
            if m.bias is not None and not named(name, KEEP_BIAS):
                nn.init.zeros_(m.bias)


class OpenStereoNet(nn.Module):
    """Predicts left and right disparity for one stereo frame; the two cLSTMs carry memory between calls.

    Where the paper is silent: features and volumes are at 1/`scale` resolution, and the cost volume is upsampled
    (ConvexUpsampler, guided by the warping error, or bilinear) to the input's H x W before soft-argmin over its
    own levels, 0, s, 2s, ... (StereoNet's choice).
    Upsampling it along d too (to D+1 levels, PSMNet's choice) costs 4x the memory. Both volumes go through one
    Match-Net (shared weights) as a batch of two, the right-to-left one mirrored so that it has the same orientation
    as the left-to-right one.
    """

    def __init__(self, cfg: Config):
        super().__init__()
        self.scale = cfg.scale
        self.fast = cfg.fast    # the fused first Match-Net layer and channels_last_3d; False: the reference path
        self.feature_net = FeatureNet(features=cfg.features, layers=cfg.feature_layers, scale=cfg.scale)
        self.feature_lstm = recurrent(cfg.features, lstm=cfg.lstm, kernel=cfg.lstm_kernel, dims=2)
        self.match_net = MatchNet(features=cfg.features, channels=cfg.match_channels, lstm=cfg.lstm,
                                  lstm_kernel=cfg.lstm_kernel, norm=cfg.match_norm,
                                  correlation=cfg.correlation)
        self.upsampler = (ConvexUpsampler(cfg.features, cfg.scale, guide=cfg.upsample_guide)
                          if cfg.upsample == "convex" else None)
        init_weights(self)

    def blocks(self) -> dict[str, list[nn.Module]]:
        """The network in five consecutive parts, input to output, for the one-block-per-frame update (MADNet's
        "portions"): updating a part near the output needs the backward pass through the parts after it only."""
        m = self.match_net
        return {"features": [self.feature_net], "feature lstm": [self.feature_lstm],
                "encoder": [m.first, *([m.correlate] if m.correlate else []), m.first_act, m.enc0, m.enc1, m.enc2],
                "bottleneck lstm": [m.lstm],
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
                                  torch.cat([right, left.flip(3)]))
        disp = s * soft_argmin(cost)                                # level k is disparity s * k
        return {"disp_left": disp[:b], "disp_right": disp[b:].flip(3), "cost": cost[:b]}
