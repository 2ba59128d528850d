"""The online loop (§4.1): for each frame, predict, record, compute the loss, backprop, one RMSProp step.

`run_online` is the one loop of the project; the CLI, the notebooks, the tests and the benchmarks all iterate it.
Besides the paper's full update (Config.adapt "full") it takes cheaper ones: "every:K" (a full update every K-th
frame, prediction only on the others), "mad" (one of the network's five blocks per frame, chosen as MADNet,
Tonioni et al. CVPR 2019, does; MADNet adapts a trained net, so from random weights the first cfg.startup_frames
updates, while the matching prior fades, update every block) and "none" (prediction only).
"""
from __future__ import annotations

import math
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np
import torch

from .config import Config
from .data.frame import to_tensor
from .loss import LossWeights, self_supervised_loss
from .median import weighted_median
from .metrics import frame_metrics, to_resolution
from .network import OpenStereoNet
from .occlusion import fill_holes, left_right_check
from .subpixel import step_map


@dataclass
class Session:
    """What the online learner carries from frame to frame: the network (with its cLSTM states), the optimizer,
    the config, the guard's memory (consecutive failures, last good weights) and MAD's (see
    `choose_block`)."""
    cfg: Config
    model: OpenStereoNet
    optimizer: RMSProp
    frames_seen: int = 0
    updates: int = 0                # frames whose update was attempted: the matching prior fades over these
    failures: int = 0
    mad: dict = field(default_factory=lambda: {"scores": None, "last": None, "losses": None})
    good: tuple[list, list] | None = field(default=None, repr=False)   # (live tensors, their saved copies)

    @classmethod
    def create(cls, cfg: Config) -> "Session":
        """Random weights from cfg.seed (§5: no pre-training)."""
        cfg.runnable()
        torch.manual_seed(cfg.seed)
        model = OpenStereoNet(cfg).to(cfg.device)
        return cls(cfg, model, RMSProp(model.parameters(), lr=cfg.lr, alpha=cfg.rms_decay,
                                       momentum=cfg.rms_momentum))

    def reset(self) -> None:
        self.model.reset()


class RMSProp:
    """RMSProp (§5): per weight, the mean square m <- alpha m + (1 - alpha) g^2, then the step
    w <- w - lr g / (sqrt(m) + eps), through a momentum buffer b <- momentum b + g / (sqrt(m) + eps) where momentum
    > 0. Each step updates the weights that have a gradient (MAD's block, or all).

    The mean square starts at the first gradient's square. PyTorch's starts it at 0, which makes the first steps
    lr * sign(grad) / sqrt(1 - alpha), 3-10x lr on every weight at once, and drove random-weight runs on real images
    to one disparity everywhere within a few frames; TensorFlow's (the paper's) starts it at 1, which makes the first
    hundred or so steps almost nothing. Starting at grad^2 gives steps of about lr from the first frame (what Adam's
    bias correction does). Otherwise it is torch.optim.RMSprop's arithmetic, op for op (its foreach path), written
    here because that class's first use imports torch._dynamo, seconds of every process's start."""

    def __init__(self, params, *, lr: float, alpha: float, momentum: float = 0.0, eps: float = 1e-8):
        self.params, self.lr, self.alpha, self.momentum, self.eps = list(params), lr, alpha, momentum, eps
        self.state: dict[torch.Tensor, dict[str, torch.Tensor]] = {}     # weight -> its mean square (and buffer)

    def zero_grad(self) -> None:
        for p in self.params:
            p.grad = None

    @torch.no_grad()
    def step(self) -> None:
        params = [p for p in self.params if p.grad is not None]
        grads = [p.grad for p in params]
        for p, g in zip(params, grads):
            if p not in self.state:
                self.state[p] = {"square_avg": g ** 2}
                if self.momentum > 0:
                    self.state[p]["momentum_buffer"] = torch.zeros_like(p)
        squares = [self.state[p]["square_avg"] for p in params]
        torch._foreach_mul_(squares, self.alpha)
        torch._foreach_addcmul_(squares, grads, grads, value=1 - self.alpha)
        avg = torch._foreach_sqrt(squares)
        torch._foreach_add_(avg, self.eps)
        if self.momentum > 0:
            buffers = [self.state[p]["momentum_buffer"] for p in params]
            torch._foreach_mul_(buffers, self.momentum)
            torch._foreach_addcdiv_(buffers, grads, avg)
            torch._foreach_add_(params, buffers, alpha=-self.lr)
        else:
            torch._foreach_addcdiv_(params, grads, avg, value=-self.lr)

    def state_tensors(self) -> list[torch.Tensor]:
        """The state's tensors, weight by weight in the weights' order."""
        return [t for p in self.params for t in self.state.get(p, {}).values()]

    def state_dict(self) -> dict:
        """{"state": {weight index: its tensors}}: the shape torch.optim's state_dict has, which load_state_dict
        also takes (its step counts and hyperparameters ignored: the config sets those)."""
        return {"state": {i: dict(self.state[p]) for i, p in enumerate(self.params) if p in self.state}}

    def load_state_dict(self, saved: dict) -> None:
        self.state = {}
        for i, tensors in saved["state"].items():
            p = self.params[int(i)]
            self.state[p] = {k: tensors[k].to(p.device) for k in ("square_avg", "momentum_buffer") if k in tensors}


def lstm_cells(model: OpenStereoNet) -> list:
    return [model.feature_lstm, model.match_net.lstm]


@dataclass
class FrameResult:
    index: int
    name: str
    loss: float
    parts: dict[str, float]
    metrics: dict[str, float]
    seconds: float
    status: str                 # "updated", "updated <block>" (mad), "predicted", "skipped: ...", "restored: ..."
    disp: np.ndarray            # (H, W) float32 left disparity at the frame's own resolution, px
    disp_right: np.ndarray
    raw: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)   # the net's left and right
                                # disparities at the input's size, before the map's steps (make_map)


def network_max_disp(cfg: Config, image_width: int) -> int:
    """cfg.max_disp (px of the images as given) in px of the network input, rounded up to a multiple of scale."""
    max_disp = cfg.max_disp if cfg.max_disp is not None else image_width / 4
    return int(math.ceil(max_disp * cfg.width / image_width / cfg.scale)) * cfg.scale


def to_input(image: np.ndarray, cfg: Config) -> torch.Tensor:
    """(H, W, 3) float image -> (1, 3, cfg.height, cfg.width) tensor on cfg.device."""
    return to_tensor(image, cfg.height, cfg.width, cfg.device)


def run_online(session: Session, frames: Iterable) -> Iterator[FrameResult]:
    """Yield one FrameResult per frame of `frames` (osn.data.Frame objects, any resolution).

    The prediction is recorded and scored before this frame's update, as all online peers do. A frame that is
    not updated (adapt "none", or between every:K's updates) is predicted without autograd and its loss is
    recorded without the matching prior. An update is skipped when the loss or the gradient is non-finite or the
    gradient is zero; after cfg.max_failures consecutive skips the last weights that gave a good loss are restored
    and the cLSTMs reset.
    """
    cfg, model = session.cfg, session.model
    torch.set_flush_denormal(True)   # x86: denormal floats (a peaked soft-argmin's far tails) made CPU steps 3-4x slower
    kind, every = cfg.schedule()
    weights = LossWeights.of(cfg)
    blocks = {name: [p for m in modules for p in m.parameters()] for name, modules in model.blocks().items()}
    names = list(blocks)
    trained = None                                # the block whose weights require gradients; None: all of them
    model.requires_grad_(True)
    for index, frame in enumerate(frames):
        start = time.perf_counter()
        h0, w0 = frame.left.shape[:2]
        left, right = to_input(frame.left, cfg), to_input(frame.right, cfg)
        learn = every > 0 and session.frames_seen % every == 0
        mad = kind == "mad" and session.updates >= cfg.startup_frames   # from scratch: all blocks while the aids last
        block = choose_block(session, names) if learn and mad else None
        if block != trained:   # autograd then computes what this update needs, no more
            for name, params in blocks.items():
                for p in params:
                    p.requires_grad_(block in (None, name))
            trained = block
        with torch.set_grad_enabled(learn):
            with torch.autocast(left.device.type, dtype=torch.bfloat16, enabled=cfg.amp):
                out = model(left, right, max_disp=network_max_disp(cfg, w0))
            out = {k: v.float() for k, v in out.items()}
            loss, parts = self_supervised_loss(left, right, out, weights,
                                               fade=fade(cfg, session.updates) if learn else 0.0)
        value = float(loss.detach())
        status = "predicted"
        if learn:
            status = _update(session, loss, value)
            session.updates += 1
        if mad:
            reward_block(session, value, block, names)
            status = f"{status} {block}" if status == "updated" else status
        raw = tuple(out[k][0, 0].detach().cpu().numpy() for k in ("disp_left", "disp_right"))
        disp = make_map(cfg, *raw, (left, right), (frame.left, frame.right), weights)
        disp, disp_right = to_resolution(disp, (h0, w0)), to_resolution(raw[1], (h0, w0))
        session.frames_seen += 1
        yield FrameResult(index, frame.name, value, parts, frame_metrics(disp, frame), time.perf_counter() - start,
                          status, disp, disp_right, raw)


def make_map(cfg: Config, disp: np.ndarray, disp_right: np.ndarray, inputs: tuple[torch.Tensor, torch.Tensor],
             views: tuple[np.ndarray, np.ndarray], weights: LossWeights) -> np.ndarray:
    """The map from the net's left and right disparities (h, w) at the input's size: the occlusion fill, the
    weighted median and the sub-pixel step as cfg sets them (osn.config.MAP_FIELDS), inputs and views as
    osn.subpixel.step_map takes them; at the input's size, or the step's. The map only: the loss and the learning
    are the same, so a FrameResult's raw outputs give the map at any values of those fields."""
    if cfg.fill_occlusions or cfg.median == "failed":
        agree = left_right_check(disp, disp_right)
    if cfg.fill_occlusions:
        disp = fill_holes(disp, agree)
    if cfg.median != "none":
        disp = weighted_median(disp, inputs[0], where=None if cfg.median == "all" else ~agree)
    if cfg.subpixel > 0:
        disp = step_map(disp, inputs, views, radius=cfg.subpixel, most=cfg.subpixel_size, w=weights,
                        guided=cfg.subpixel_guided)
    return disp


def choose_block(session: Session, names: list[str]) -> str:
    """MAD's choice of the block to update (one of `names`): a sample from the softmax of the blocks' scores,
    seeded by cfg.seed and the frame count (so that a run, and a run continued from a checkpoint, are
    reproducible)."""
    mad = session.mad
    if mad["scores"] is None:
        mad["scores"] = [0.0] * len(names)
    scores = np.asarray(mad["scores"])
    prob = np.exp(scores - scores.max())
    rng = np.random.default_rng([session.cfg.seed, session.frames_seen])
    return names[rng.choice(len(names), p=prob / prob.sum())]


def reward_block(session: Session, loss: float, block: str, names: list[str]) -> None:
    """MADNet's reward (Tonioni et al. 2019, Alg. 1): how far this frame's loss is below the one that the last two
    frames' trend predicts (2 L[t-1] - L[t-2]) is credited to the block updated one frame before (its update is
    what this frame's prediction is the first to show); all scores decay by 0.99. `block`: this frame's, chosen
    by choose_block."""
    mad = session.mad
    if not math.isfinite(loss):
        mad["last"] = None
        return
    prev, prev2 = mad["losses"] if mad["losses"] else (loss, loss)
    gain = 2 * prev - prev2 - loss
    mad["scores"] = [0.99 * v for v in mad["scores"]]
    if mad["last"] is not None:
        mad["scores"][names.index(mad["last"])] += 0.01 * gain
    mad["last"], mad["losses"] = block, (loss, prev)


def fade(cfg: Config, updates: int) -> float:
    """The weight of the start-up aids at this update (the count of updates before it): 1 at the first, 0 from
    cfg.startup_frames on (1 for ever if it is 0). The aids are the matching prior (osn.loss.matching_prior_term)
    and the coarse levels of the loss pyramid: they get a net from random weights off the ground, and kept on they
    hold it back (docs/design.md)."""
    if cfg.startup_frames <= 0:
        return 1.0
    return max(0.0, 1 - updates / cfg.startup_frames)


def guarded_tensors(session: Session) -> list[torch.Tensor]:
    """The tensors that the guard copies aside: the weights, then RMSProp's state tensors, in the weights' order
    (the first update has no state yet: the weights alone)."""
    opt = session.optimizer
    return [p.detach() for p in opt.params] + opt.state_tensors()


def remember_good(session: Session) -> None:
    """Copy the weights and RMSProp's state (mean squares, momentum) aside, into the same buffers from the second
    frame on: what the guard restores."""
    live = guarded_tensors(session)
    with torch.no_grad():
        if session.good is None or len(session.good[0]) != len(live):
            session.good = (live, [t.clone() for t in live])
        else:
            for saved, t in zip(session.good[1], live):
                saved.copy_(t)


def _update(session: Session, loss: torch.Tensor, value: float) -> str:
    cfg, model, opt = session.cfg, session.model, session.optimizer
    problem = None if math.isfinite(value) else "non-finite loss"
    if problem is None:
        remember_good(session)
        opt.zero_grad()
        loss.backward()
        norm = torch.nn.utils.get_total_norm([p.grad for p in model.parameters() if p.grad is not None])
        if not torch.isfinite(norm):
            problem = "non-finite gradient"
        elif norm == 0:
            problem = "zero gradient"     # a dead net (e.g. every disparity out of range): restoring may revive it
        else:
            opt.step()
    if problem is None:
        session.failures = 0
        return "updated"
    session.failures += 1
    if session.failures >= cfg.max_failures and session.good is not None:
        with torch.no_grad():
            for live, saved in zip(*session.good):
                live.copy_(saved)
        model.reset()
        session.failures = 0
        return f"restored last good weights after: {problem}"
    return f"skipped: {problem}"
