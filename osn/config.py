"""One config, one source of truth: every knob of osn.

Each field's comment says where its value comes from: "§N" is the paper's (Zhong, Li, Dai 2018); "paper silent" is a
choice where the paper says nothing, shared by both methods; "osn:" marks one of osn's additions to the paper's
method, which the `paper` method turns off (METHODS); "opt-in" is off in both. A field's comment is also its --help
text and, for the fields where the two methods differ, the reason in the table `differences()` makes.
"""
from __future__ import annotations

import dataclasses
import inspect
import re
from dataclasses import dataclass

from .errors import NoGPU, UsageError


@dataclass
class Config:
    # the network's shape: what a checkpoint fixes (ARCHITECTURE)
    features: int = 32              # §3.2: "the output feature has a dimensionality of 32"
    feature_layers: int = 18        # §3.2: "18 convolutional layers ... 3x3 kernels and skip connections"
    scale: int = 4                  # paper silent (its H x W volume does not fit): features, volume at 1/4, as PSMNet
    match_channels: int = 16        # paper silent: width of the 3D hourglass at full volume resolution
    lstm: bool = True               # §3.5: two cLSTMs; False: each a plain conv block (ablation types 1, 2)
    lstm_kernel: int = 3            # §3.5: "very small kernels for the cLSTM (e.g. 3x3)"
    match_norm: bool = False        # opt-in: an instance norm after each Match-Net 3D conv but the projection, so
                                    # that its activations' scale cannot drift; it helps the shared KITTI video, not
                                    # the repeated pairs
    correlation: int = 0            # opt-in: the two views' correlation in this many groups of features (GwcNet),
                                    # a second input to the Match-Net's first 3D conv beside §3.3's concatenation;
                                    # 0: off
    upsample: str = "convex"        # osn: cost to H x W by a learned convex upsampler (RAFT): sharp edges; or bilinear
    # the prediction
    upsample_guide: float = 20.0    # osn: upsampler's cell logits minus this x their warping error (edge side); 0: off
    fill_occlusions: bool = True    # osn: the map's pixels failing the left-right check filled from the background
    median: str = "failed"          # osn: the map's disparities to their neighbours' weighted median, by distance and
                                    # colour (osn.median, FCVF's): where the left-right check fails (failed), all, none
    subpixel: float = 2.0           # osn: each of the map's disparities to the data term's minimum within this
                                    # many px of the input (osn.subpixel), between the cost's levels; 0: off
    subpixel_size: float = 2.0      # osn: the step at the frame's size, kept between the input's and this many
                                    # times it each way, where the views have more detail (docs/design.md); 1: at the
                                    # input's
    subpixel_guided: bool = True    # osn: the step's window mean by FCVF's colour guided filter (edge-aware); False:
                                    # a box
    # the loss (§4.2)
    mu: float = 0.05                # §4.2: weight of the regularization term
    lambda1: float = 0.8            # §4.2: SSIM weight
    lambda2: float = 0.1            # §4.2: L1 + gradient weight
    census: float = 0.5             # osn: soft census distance (UnFlow) in the data term: faint texture counts; 0: off
    loss_scales: int = 4            # osn: photometric loss on a pyramid of this many levels: a longer reach; 1: off
    loss_scales_kept: int = 2       # osn: the pyramid's levels that stay; the coarser ones fade out over startup_frames
    matching_prior: float = 0.1     # osn: cross-entropy to a block matcher's costs, against one disparity everywhere
    prior_temperature: float = 0.02 # osn: its temperature, in units of the warping error (images in [0, 1])
    startup_frames: int = 100       # osn: the start-up aids (prior, coarse levels) fade over these updates; 0: never
    # the online learning (§4.1, §5)
    adapt: str = "full"             # §4.1: full (all weights every frame); cheaper: mad, every:K, none (osn.online)
    lr: float = 5e-4                # osn: 5e-4 with momentum 0.5, the same step along a steady gradient; §5: 1e-3
    rms_momentum: float = 0.5       # osn: momentum, against a repeated pair's bursts of rising loss; §5: none
    rms_decay: float = 0.9          # paper silent: RMSProp decay, TensorFlow's default (the paper's framework)
    max_failures: int = 5           # osn: consecutive updates skipped (a non-finite loss or gradient, or a zero
                                    # gradient) before the last good weights are restored
    # the run
    height: int = 256               # network input height; §5: "all images rescaled to 256x512"
    width: int = 512                # network input width
    max_disp: int | None = None     # largest disparity, px of the images as given; None: a quarter of their width
    fast: bool = True               # the same computation, faster (osn.volume.volume_conv); False: the reference
    amp: bool = False               # the network in bfloat16 (autocast, CPU or CUDA), the loss in float32
    seed: int = 0                   # the random weights (§5: no pre-training) and the built-in videos
    device: str = "cpu"             # where the network runs: cpu, cuda, cuda:N

    def __post_init__(self):
        self.check()  # a bad value fails here, where the config is made

    def check(self) -> None:
        """Raise UsageError for a value no run can use, its message starting with the field's name and value (the
        CLI prefixes "--"). nan and infinity fail every numeric check."""
        self.schedule()
        if self.upsample not in ("convex", "bilinear"):
            raise UsageError(f"upsample {self.upsample!r}: expected convex or bilinear")
        if self.median not in ("none", "failed", "all"):
            raise UsageError(f"median {self.median!r}: expected failed, all or none")
        if not 0 <= self.correlation <= self.features or self.correlation and self.features % self.correlation:
            raise UsageError(f"correlation {self.correlation}: expected 0 or a divisor of features ({self.features})")
        if not self.loss_scales_kept >= 1:
            raise UsageError(f"loss_scales_kept {self.loss_scales_kept}: at least 1 level stays")
        positive = ("height", "width", "features", "feature_layers", "scale", "match_channels", "lstm_kernel",
                    "loss_scales", "lr", "prior_temperature", "max_failures")
        weights = ("mu", "lambda1", "lambda2", "census", "matching_prior", "upsample_guide", "subpixel",
                   "startup_frames")
        for name in positive + weights:
            value, strict = getattr(self, name), name in positive
            if not (0 < value < float("inf") if strict else 0 <= value < float("inf")):
                raise UsageError(f"{name} {value}: must be finite and {'above' if strict else 'at least'} 0")
        if not 1 <= self.subpixel_size < float("inf"):
            raise UsageError(f"subpixel_size {self.subpixel_size}: must be finite and at least 1 (the input's size)")
        if self.max_disp is not None and not self.max_disp > 0:
            raise UsageError(f"max_disp {self.max_disp}: must be positive")
        for name in ("rms_momentum", "rms_decay"):
            if not 0 <= getattr(self, name) < 1:
                raise UsageError(f"{name} {getattr(self, name)}: must be at least 0 and below 1")

    def schedule(self) -> tuple[str, int]:
        """adapt as (kind, K): ("full", 1), ("mad", 1), ("every", K) or ("none", 0); K: update every K-th frame."""
        kind, _, k = self.adapt.partition(":")
        if kind in ("full", "mad", "none") and not k:
            return kind, 0 if kind == "none" else 1
        if kind == "every" and k.isdigit() and int(k) >= 1:
            return kind, int(k)
        raise UsageError(f"adapt {self.adapt!r}: expected full, mad, every:K (K >= 1) or none")

    def runnable(self, where: str = "") -> "Config":
        """This config, where a run can use it: a size the network takes (check() leaves that to here, as sizes are
        made on the way) and a device torch sees; else UsageError or NoGPU. `where` says where the device came from.
        The CLI, the notebooks and the online loop all call it."""
        if (self.height, self.width) != (near := self.nearest_size()):
            raise UsageError(f"height {self.height} width {self.width}: the network takes multiples of "
                             f"{4 * self.scale}; nearest valid size: height {near[0]} width {near[1]}")
        if self.device.startswith("cuda"):
            import torch
            if not torch.cuda.is_available():
                raise NoGPU(f"device {self.device!r}{where}: torch sees no CUDA GPU here; run on the cpu "
                            "(--device cpu, -p device cpu or -p preset cpu)")
        return self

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
ARCHITECTURE = ("features", "feature_layers", "scale", "match_channels", "lstm", "lstm_kernel", "match_norm",
                "correlation", "upsample")

# the fields of the map's steps (osn.online.make_map): the loss and the learning are the same at any values of them
MAP_FIELDS = ("fill_occlusions", "median", "subpixel", "subpixel_size", "subpixel_guided")

# The two methods every notebook runs: the paper's (§3-§5 as written; where it is silent, the plainest choice of
# the works it builds on) and osn's defaults. Each sets the same fields, those where they differ.
METHODS = {
    "paper": dict(upsample="bilinear", upsample_guide=0.0, fill_occlusions=False, median="none", subpixel=0.0,
                  census=0.0, loss_scales=1, loss_scales_kept=1, matching_prior=0.0, lr=1e-3, rms_momentum=0.0),
}
METHODS["osn"] = {name: getattr(Config(), name) for name in METHODS["paper"]}
# osn's additions in the order of the fields above: (the fields each sets to osn's value, the scenes it was chosen on,
# as the project's history records them: a setting chosen on a scene is no evidence on that scene)
EARLY = ("Motorcycle", "Art", "Rocks1")
ADDITIONS = {
    "guided convex upsampler": (("upsample", "upsample_guide"), EARLY + ("Teddy", "Books")),
    "occlusion fill": (("fill_occlusions",), ("Art",)),
    "weighted median": (("median",), ("venus", "A-0032-0006", "dmb-0", "Art")),
    "sub-pixel step": (("subpixel",), ("venus", "A-0032-0006", "dmb-0", "Books", "Motorcycle", "tsukuba")),
    "census": (("census",), ("Art", "Books", "Cones", "Laundry", "Moebius", "Motorcycle", "Plastic", "Reindeer",
                             "Rocks1", "Teddy", "tsukuba", "venus", "random dots")),
    "pyramid": (("loss_scales", "loss_scales_kept"), EARLY),
    "matching prior": (("matching_prior",), EARLY + ("random dots",)),
    "momentum": (("lr", "rms_momentum"), EARLY),
}
LABELS = {"paper": "osn, the paper's method", "osn": "osn (defaults)", "sgbm": "StereoSGBM"}

PRESETS = {
    "cpu": Config(height=128, width=256),
    "gpu": Config(height=256, width=512, device="cuda"),   # the paper's scale
    "paper": Config(height=256, width=512, **METHODS["paper"]),   # the paper's method at the paper's scale
}


def method_of(cfg: Config) -> str | None:
    """The name of the method whose fields cfg has (METHODS), or None for a mix."""
    return next((name for name, fields in METHODS.items()
                 if all(getattr(cfg, k) == v for k, v in fields.items())), None)


def differences() -> list[dict]:
    """One row per field where the paper's method and osn's defaults differ: the two values and the field's comment
    (its reason), generated from the two Config objects."""
    paper, osn, why = Config(**METHODS["paper"]), Config(), field_help()
    return [{"field": f.name, "paper": getattr(paper, f.name), "osn": getattr(osn, f.name), "why": why[f.name]}
            for f in dataclasses.fields(Config) if getattr(paper, f.name) != getattr(osn, f.name)]


def field_help() -> dict[str, str]:
    """Each Config field's trailing comment above, with the comment lines indented under it: its --help text."""
    source = inspect.getsource(Config)
    found = re.findall(r"^\s+(\w+):[^=#\n]+=[^#\n]+#\s*(.+)$((?:\n {8,}#.*)*)", source, flags=re.M)
    return {name: " ".join([first, *re.findall(r"#\s*(.+)", more)]) for name, first, more in found}
