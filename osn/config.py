"""One config, one source of truth: every knob of osn, with the paper's value as its default."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass


@dataclass
class Config:
    # input
    height: int = 256               # network input height; §5: "all images rescaled to 256x512"
    width: int = 512                # network input width
    max_disp: int | None = None     # largest disparity, px of the images as given; None: a quarter of their width
    # network (§3)
    features: int = 32              # §3.2: "the output feature has a dimensionality of 32"
    feature_layers: int = 18        # §3.2: "18 convolutional layers ... 3x3 kernels and skip connections"
    scale: int = 4                  # paper silent: features and volume at 1/4 resolution (GC-Net/PSMNet), cost upsampled
    match_channels: int = 16        # paper silent: width of the 3D hourglass at full volume resolution
    lstm: bool = True               # §3.5: two cLSTMs; False: each replaced by a plain conv block (ablation types 1, 2)
    lstm_kernel: int = 3            # §3.5: "very small kernels for the cLSTM (e.g. 3x3)"
    upsample: str = "convex"        # paper silent: the cost volume to H x W, learned (ConvexUpsampler) or "bilinear"
    upsample_guide: float = 20.0    # paper silent: convex upsampling's cell logits minus this x their warping error; 0: off
    argmin_radius: int = 0          # paper silent: soft-argmin over the levels this near the likeliest; 0: all (§3.4)
    fast: bool = True               # the same computation, faster (osn.volume.volume_conv); False: the reference
    amp: bool = False               # the network in bfloat16 (autocast, CPU or CUDA), the loss in float32
    fill_occlusions: bool = False   # paper silent: pixels failing the left-right check filled from the background
    # loss (§4.2)
    mu: float = 0.05                # weight of the regularization term
    lambda1: float = 0.8            # SSIM weight
    lambda2: float = 0.1            # L1 + gradient weight
    census: float = 0.5             # paper silent: weight of a soft census distance (UnFlow) in the data term; 0: off
    loss_scales: int = 4            # paper silent: photometric loss on an image pyramid of this many levels
    loss_scales_kept: int = 2       # its levels that stay: the coarser ones fade out with the prior (prior_frames)
    lr_consistency: float = 0.0     # paper silent: weight of |d_L - warp(d_R)|, from the right-to-left volume; 0: off
    matching_prior: float = 0.1     # paper silent: weight of the cross-entropy to the warping-error distribution
    prior_temperature: float = 0.02 # its temperature, in units of the warping error (images in [0, 1])
    prior_frames: int = 100         # the start-up aids fade out linearly over this many updates (0: never)
    # online learning (§4.1, §5)
    adapt: str = "full"             # full (§4.1: all weights every frame), mad, every:K, none (osn.online)
    lr: float = 5e-4                # §5's constant 0.001 is lr / (1 - rms_momentum): the step along a steady gradient
    rms_momentum: float = 0.5       # paper silent; without momentum a repeated pair's loss rises in bursts (README)
    rms_decay: float = 0.9          # RMSProp decay: TensorFlow's default (the paper's framework)
    spike_factor: float = 5.0       # a loss above this multiple of its running mean skips the update
    max_failures: int = 5           # consecutive skipped updates before the last good weights are restored
    seed: int = 0
    device: str = "cpu"

    def __post_init__(self):
        self.schedule()  # a bad adapt fails here, where the config is made
        if self.upsample not in ("convex", "bilinear"):
            raise ValueError(f"upsample {self.upsample!r}: expected convex or bilinear")
        if self.loss_scales_kept < 1:
            raise ValueError(f"loss_scales_kept {self.loss_scales_kept}: at least 1 level stays")

    def schedule(self) -> tuple[str, int]:
        """adapt as (kind, K): ("full", 1), ("mad", 1), ("every", K) or ("none", 0); K: update every K-th frame."""
        kind, _, k = self.adapt.partition(":")
        if kind in ("full", "mad", "none") and not k:
            return kind, 0 if kind == "none" else 1
        if kind == "every" and k.isdigit() and int(k) >= 1:
            return kind, int(k)
        raise ValueError(f"adapt {self.adapt!r}: expected full, mad, every:K (K >= 1) or none")

    def nearest_size(self) -> tuple[int, int]:
        """The (height, width) nearest to this config's that the network takes: multiples of 4 * scale (its deepest
        level is 1/(4 * scale) of the input), at least one of them. A valid config's own size."""
        m = 4 * self.scale
        return tuple(max(m, round(n / m) * m) for n in (self.height, self.width))

    def replace(self, **changes) -> "Config":
        return dataclasses.replace(self, **changes)

    def architecture_changes(self, changes: dict) -> list[str]:
        """The ARCHITECTURE fields that `changes` would set away from this config's (a checkpoint fixes them)."""
        return [name for name in ARCHITECTURE if name in changes and changes[name] != getattr(self, name)]


# the fields that shape the weights: a checkpoint fixes them
ARCHITECTURE = ("features", "feature_layers", "scale", "match_channels", "lstm", "lstm_kernel", "upsample")

PRESETS = {
    "cpu": Config(height=128, width=256),
    "gpu": Config(height=256, width=512, device="cuda"),  # the paper's scale
}
