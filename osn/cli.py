"""`osn run`: learn online on a stereo video and write its disparities, per-frame metrics and a summary.

The Config flags (--height, --lr, --no-lstm, ...) are generated from the dataclass, with its comments as help.
A run keeps in its --out folder what `osn run --resume OUT` needs to continue it: run.json (its arguments) and
checkpoint.pt (the session), written every --checkpoint-every frames, when the run is stopped (Ctrl-C or SIGTERM:
the frame in progress ends first) and at its end. A resumed run appends to metrics.csv, writes its part of the
colour video as the next segment (disparity.mp4, then disparity-2.mp4, ...) and a summary.json of the whole run.
"""
from __future__ import annotations

import argparse
import dataclasses
import datetime
import itertools
import json
import os
import signal
import sys
import threading
import types
import typing
import warnings
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import torch

import osn

from . import record, report
from .baselines import run_sgbm, sgbm
from .checkpoint import checkpoint_config, load_checkpoint, save_checkpoint
from .config import ARCHITECTURE, PRESETS, Config, field_help
from .data import (LAYOUTS, SPECS, DataError, FrameSequence, StereoVideo, folder, open_source, repeat, resize_frame,
                   write_kitti_png)
from .errors import NoGPU, OsnError, UsageError
from .online import FrameResult, Session, network_max_disp, run_online
from .plot import colorize_disparity

RUN, CHECKPOINT, VIDEO = "run.json", "checkpoint.pt", "disparity.mp4"
RESULTS = ("metrics.csv", "summary.json", RUN, CHECKPOINT, VIDEO)
TEXT_COLUMNS = ("name", "status")       # metrics.csv's columns that are not numbers
PATH_ARGS = ("left", "right", "gt", "video", "left_video", "right_video", "checkpoint", "save_checkpoint")
VIDEO_ARGS = ("layout", "half", "swap", "start", "end", "stride")
FOLDER_FPS = 10                         # disparity.mp4's frame rate where the input states none


class Parser(argparse.ArgumentParser):
    """argparse with its errors raised as UsageError, so that a malformed command line is one line too."""

    def error(self, message):
        raise UsageError(message)

    def exit(self, status=0, message=None):     # after --help: return the status from main, exit nowhere below it
        if message:
            print(message, end="", file=sys.stderr)
        raise Done(status)


class Done(Exception):
    """The command line asked for nothing to run (--help)."""


def count(minimum: int):
    """An argparse type: a whole number of at least `minimum`."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: expected a whole number") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{value}: must be at least {minimum}")
        return value
    return parse


def add_config_flags(parser: argparse.ArgumentParser) -> None:
    """One flag per Config field; a bool defaulting to True becomes --no-<name>. Unset flags stay out of the
    namespace (SUPPRESS), so the preset and the checkpoint decide them."""
    group = parser.add_argument_group("config (osn.config.Config; unset: the preset's, or the checkpoint's, value)")
    hints, helps = typing.get_type_hints(Config), field_help()
    for f in dataclasses.fields(Config):
        flag, kind = f.name.replace("_", "-"), hints[f.name]
        presets = "".join(f"; {name} preset: {getattr(c, f.name)}" for name, c in PRESETS.items()
                          if getattr(c, f.name) != f.default)
        text = f"{helps.get(f.name, f.name)} [default {f.default}{presets}]".replace("%", "%%")
        if kind is bool:
            group.add_argument(f"--no-{flag}" if f.default else f"--{flag}", dest=f.name, default=argparse.SUPPRESS,
                               action="store_false" if f.default else "store_true", help=text)
            continue
        if isinstance(kind, types.UnionType) or typing.get_origin(kind) is typing.Union:
            kind = next(t for t in typing.get_args(kind) if t is not type(None))
        group.add_argument(f"--{flag}", dest=f.name, type=kind, default=argparse.SUPPRESS,
                           metavar=kind.__name__.upper(), help=text)


def parser() -> argparse.ArgumentParser:
    top = Parser(prog="osn", description=osn.__doc__)
    commands = top.add_subparsers(dest="command", required=True)
    p = commands.add_parser("run", help="learn online on a stereo video", description=__doc__)
    report.register(commands)
    data = p.add_argument_group("input")
    data.add_argument("--left", metavar="L", help="left images: a folder (sorted by name), a glob or one file")
    data.add_argument("--right", metavar="R", help="right images, as --left")
    data.add_argument("--source", metavar="SPEC", help=" | ".join(SPECS))
    data.add_argument("--gt", metavar="G", help="ground-truth disparities for --left/--right, as --left")
    data.add_argument("--gt-format", choices=("kitti", "png", "pfm", "npy"), help="default: from the extension")
    data.add_argument("--gt-scale", type=float, default=1.0, metavar="S",
                      help="png ground truth: disparity = value / scale (1)")
    data.add_argument("--repeat", type=count(1), metavar="N",
                      help="each frame of the input N times in a row: a pair as an N-frame video (§5.3)")
    data.add_argument("--frames", type=count(1), metavar="N",
                      help="stop after N frames (--source seasons: N per condition)")
    data.add_argument("--video", metavar="FILE", help="a video file holding both views, as --layout says")
    data.add_argument("--layout", choices=LAYOUTS, default="sbs",
                      help="--video's views: sbs side by side (left | right; default), tab top (left) and bottom")
    data.add_argument("--half", action="store_true",
                      help="--video's views are squeezed to half its width (sbs) or height (tab): stretch them back")
    data.add_argument("--swap", action="store_true", help="the video's views in the other order: right first")
    data.add_argument("--left-video", metavar="A", help="the left view's video file (with --right-video)")
    data.add_argument("--right-video", metavar="B",
                      help="the right view's, of the same frame size (of another length: up to the shorter's end)")
    data.add_argument("--start", metavar="POS", help="video input from this frame number or time (e.g. 12.5s)")
    data.add_argument("--end", metavar="POS", help="video input up to this frame number or time (not included)")
    data.add_argument("--stride", type=count(1), default=1, metavar="K", help="video input: every K-th frame (1)")
    run = p.add_argument_group("run")
    run.add_argument("--preset", choices=sorted(PRESETS), default="cpu", help="the config to start from (cpu)")
    run.add_argument("--method", choices=("osn", "sgbm"), default="osn",
                     help="osn (default), or sgbm: OpenCV's baseline, no learning")
    run.add_argument("--checkpoint", metavar="IN", help="continue from this osn checkpoint")
    run.add_argument("--save-checkpoint", metavar="OUT", help="save the session here at the end")
    run.add_argument("--out", metavar="DIR", help="output folder: disp/NNNNNN.png, metrics.csv, summary.json, "
                     "preview.png, disparity.mp4, run.json, checkpoint.pt")
    run.add_argument("--overwrite", action="store_true", help="replace the results already in --out")
    run.add_argument("--resume", metavar="OUT",
                     help="continue the stopped run in OUT, with its own arguments (OUT/run.json): no other flags")
    run.add_argument("--checkpoint-every", type=count(0), default=0, metavar="N",
                     help="also write OUT/checkpoint.pt every N frames (0, default: when stopped and at the end)")
    run.add_argument("--save-every", type=count(0), default=1, metavar="K",
                     help="write every K-th frame's disp/NNNNNN.png (1; 0: none)")
    run.add_argument("--video-out", choices=("disp", "side", "none"), default="disp",
                     help="OUT/disparity.mp4: the disparity in colour from 0 to --max-disp (disp, default), beside the "
                     "left view (side), or none")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    add_config_flags(p)
    p.add_argument("--no-backprop", dest="adapt", action="store_const", const="none", default=argparse.SUPPRESS,
                   help="the paper's 'without backprop' (ablation types 1, 3): --adapt none")
    return top


def main(argv: list[str] | None = None) -> int:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("default")
            warnings.showwarning = show_warning
            args = parser().parse_args(argv)
            return report.main(args) if args.command == "report" else run(args)
    except Done as e:
        return int(e.args[0] or 0)
    except OsnError as e:   # bad usage or data (UsageError, DataError, ...): one line
        print(f"osn: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\nosn: interrupted before the first frame", file=sys.stderr)
        return 130


def show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A warning while osn runs: one line on stderr, as its errors are."""
    print(f"osn: warning: {' '.join(str(message).split())}", file=sys.stderr)


def run(args: argparse.Namespace, *, on_frame: Callable[[FrameResult], None] | None = None) -> int:
    """`osn run` with parsed arguments; on_frame(result) is called once each frame's outputs are written."""
    resumed = read_run(args) if args.resume else None
    if resumed:
        args = resumed["args"]
    out = check_out(args)
    cfg, overrides = configure(args)
    session = load_checkpoint(args.checkpoint, **overrides) if args.checkpoint else (
        Session.create(cfg) if args.method == "osn" else None)
    done = session.frames_seen - resumed["frames_seen_before"] if resumed else 0   # frames of this run so far
    frames, total, fps = open_frames(args, cfg, skip=done)
    (out / "disp").mkdir(parents=True, exist_ok=True)
    if not resumed:
        for stale in [*(out / "disp").glob("[0-9]" * 6 + ".png"), *out.glob("disparity*.mp4"), out / CHECKPOINT]:
            stale.unlink(missing_ok=True)                 # from the run --overwrite replaces
        write_run(out / RUN, args, frames_seen_before=session.frames_seen if session else 0)
    watched = Watched(frames)
    results = run_online(session, watched) if session else run_sgbm(cfg, watched)
    video = DisparityVideo(next_segment(out), fps=fps or FOLDER_FPS, side=args.video_out == "side") \
        if args.video_out != "none" else None
    played, last, failure, whole = done, None, None, True
    recorder = record.Recorder(out / "metrics.csv", total=total, keep=done if resumed else None, quiet=args.quiet)
    with recorder, Stop() as stop:
        try:
            for r in results:
                r = dataclasses.replace(r, index=done + r.index)
                if args.save_every and r.index % args.save_every == 0:
                    write_kitti_png(out / "disp" / f"{r.index:06d}.png", r.disp)
                recorder.add(record.frame_row(r, loss=session is not None))
                if video:
                    video.write(r.disp, watched.frame.left, vmax=cfg.max_disp or r.disp.shape[1] / 4)
                if session and args.checkpoint_every and (r.index + 1) % args.checkpoint_every == 0:
                    save_checkpoint(session, out / CHECKPOINT)
                played, last = r.index + 1, r.disp
                if on_frame:
                    on_frame(r)
                if stop.signum:
                    break
        except KeyboardInterrupt:   # a second signal, or one raised inside a frame: the session may be mid-update
            whole = False
        except DataError as e:  # a frame that fails to load midway: keep the frames before it, then report it
            failure = e
        finally:
            if video:
                video.close()
    code = 128 + (stop.signum or signal.SIGINT) if stop.signum or not whole else 0
    if code:
        print(f"\nosn: interrupted after {played} frames; writing what exists to {out}"
              + ("" if whole else f" (mid-frame: {CHECKPOINT} stays at its last save)"), file=sys.stderr)
    if last is not None:
        cv2.imwrite(str(out / "preview.png"), cv2.cvtColor(colorize_disparity(last), cv2.COLOR_RGB2BGR))
    if session is not None:
        cfg = session.cfg
        if whole:
            save_checkpoint(session, out / CHECKPOINT)
            if args.save_checkpoint:
                save_checkpoint(session, args.save_checkpoint)
    write_summary(out / "summary.json", record.read_csv(out / "metrics.csv"), cfg=cfg, method=args.method,
                  session=session, interrupted=code != 0)
    if failure is not None:
        raise failure
    return code


class Stop:
    """SIGINT (Ctrl-C) and SIGTERM while the frames run: the frame in progress ends, then the run stops (signum
    says which came); a second signal raises KeyboardInterrupt at once."""

    def __init__(self):
        self.signum, self.previous = None, {}

    def __enter__(self) -> "Stop":
        if threading.current_thread() is threading.main_thread():   # where Python delivers signals
            self.previous = {s: signal.signal(s, self.handle) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def handle(self, signum, frame) -> None:
        if self.signum is not None:
            raise KeyboardInterrupt
        self.signum = signum

    def __exit__(self, *exc) -> None:
        for s, handler in self.previous.items():
            signal.signal(s, handler)


class Watched:
    """Frames that remember the last one handed out: the frame of the result that run_online (or run_sgbm) has just
    yielded, as both take a frame, yield its result, then take the next."""

    def __init__(self, frames):
        self.frames, self.frame = frames, None

    def __iter__(self):
        for self.frame in self.frames:
            yield self.frame


class DisparityVideo:
    """A colour video of the disparities (osn.plot.colorize_disparity from 0 to vmax px), alone or beside the left
    view, at the size of the first frame (padded to even sizes, which the encoder needs); mp4v is the codec that
    opencv-python-headless writes."""

    def __init__(self, path: Path, *, fps: float, side: bool):
        self.path, self.fps, self.side, self.writer, self.shape = path, fps, side, None, None

    def write(self, disp: np.ndarray, left: np.ndarray, *, vmax: float) -> None:
        image = colorize_disparity(disp, vmax)
        if self.side:
            image = np.concatenate([(np.clip(left, 0, 1) * 255).round().astype(np.uint8), image], axis=1)
        if self.writer is None:
            self.shape = image.shape[:2]
            h, w = self.shape
            self.writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps,
                                          (w + w % 2, h + h % 2))
            if not self.writer.isOpened():
                raise DataError(f"{self.path}: OpenCV cannot write an mp4v video here")
        h, w = self.shape
        if image.shape[:2] != (h, w):
            image = cv2.resize(image, (w, h), interpolation=cv2.INTER_NEAREST)
        image = cv2.copyMakeBorder(image, 0, h % 2, 0, w % 2, cv2.BORDER_CONSTANT)
        self.writer.write(cv2.cvtColor(image, cv2.COLOR_RGB2BGR))

    def close(self) -> None:
        if self.writer is not None:
            self.writer.release()


def next_segment(out: Path) -> Path:
    """disparity.mp4, or for a resumed run the first of disparity-2.mp4, disparity-3.mp4, ... not yet written."""
    path, k = out / VIDEO, 1
    while path.exists():
        k += 1
        path = out / f"{Path(VIDEO).stem}-{k}{Path(VIDEO).suffix}"
    return path


def run_defaults() -> dict:
    return vars(parser().parse_args(["run"]))


def read_run(args) -> dict:
    """For --resume OUT: OUT/run.json, with its arguments as a namespace set to continue from OUT/checkpoint.pt."""
    out = Path(args.resume)
    defaults, unset = run_defaults(), object()     # the Config flags are absent from defaults: given if present
    given = [k for k, v in vars(args).items() if k not in ("resume", "quiet") and v != defaults.get(k, unset)]
    if given:
        raise UsageError(f"--resume {out} continues the run with its own arguments ({out / RUN}); "
                         f"drop --{given[0].replace('_', '-')}")
    if not (out / RUN).is_file():
        raise UsageError(f"{out}: no {RUN} to resume from (every osn run writes one in its --out as it starts)")
    if not (out / CHECKPOINT).is_file():
        raise UsageError(f"{out}: no {CHECKPOINT} to resume from (--method osn writes one every --checkpoint-every "
                         "frames, when stopped and at the end; sgbm none)")
    try:
        saved = json.loads((out / RUN).read_text())
        resumed = argparse.Namespace(**{**defaults, **saved["args"]})
        before = int(saved["frames_seen_before"])
    except (ValueError, KeyError, TypeError) as e:
        raise UsageError(f"{out / RUN}: not an osn run file ({type(e).__name__}: {e})") from None
    resumed.out = resumed.resume = str(out)
    resumed.quiet, resumed.checkpoint = args.quiet, str(out / CHECKPOINT)
    return {"args": resumed, "frames_seen_before": before}


def write_run(path: Path, args, *, frames_seen_before: int) -> None:
    """run.json: the arguments (the paths made absolute) and the session's frame count before the run's first frame
    (not 0 from a --checkpoint), from which --resume reopens the same input and config."""
    kept = {k: os.path.abspath(v) if k in PATH_ARGS and v else v for k, v in vars(args).items()
            if k not in ("resume", "overwrite", "quiet")}
    path.write_text(json.dumps({"args": kept, "frames_seen_before": frames_seen_before, "osn": osn.__version__},
                               indent=2) + "\n")








def check_out(args) -> Path:
    if not args.out:
        raise UsageError("no --out: give the folder for the results (or --resume a stopped run's)")
    out = Path(args.out)
    held = [name for name in RESULTS if (out / name).exists()]
    if held and not args.overwrite and not args.resume:
        raise UsageError(f"{out}: already holds results ({', '.join(held)}); pass --overwrite, another --out, "
                         "or --resume it")
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out}: exists and is not a folder")
    return out


def configure(args) -> tuple[Config, dict | None]:
    """preset < checkpoint's config < explicit flags. Returns the config and, with --checkpoint, the overrides
    to hand to load_checkpoint."""
    flags = {f.name: getattr(args, f.name) for f in dataclasses.fields(Config) if hasattr(args, f.name)}
    try:
        cfg, overrides = PRESETS[args.preset].replace(**flags), None
    except ValueError as e:  # Config.check: "<field> <value>: ..."
        name, _, rest = str(e).partition(" ")
        raise UsageError(f"--{name.replace('_', '-')} {rest}") from None
    if args.checkpoint:
        if args.method != "osn":
            raise UsageError("--checkpoint: only --method osn learns; sgbm has no checkpoint")
        saved = checkpoint_config(args.checkpoint)
        if changed := saved.architecture_changes(flags):
            raise UsageError(f"{args.checkpoint}: --{changed[0].replace('_', '-')} would change the checkpoint's "
                             f"architecture ({changed[0]}={getattr(saved, changed[0])}); drop the flag")
        overrides = {k: v for k, v in flags.items() if k not in ARCHITECTURE}
        cfg = saved.replace(**overrides)
    if args.save_checkpoint and args.method != "osn":
        raise UsageError("--save-checkpoint: only --method osn learns; sgbm has no checkpoint")
    if args.save_checkpoint and not Path(args.save_checkpoint).resolve().parent.is_dir():
        raise UsageError(f"{args.save_checkpoint}: its folder does not exist")
    try:
        return cfg.runnable(" (from --preset, --device or the checkpoint)"), overrides
    except NoGPU:
        raise
    except UsageError as e:     # "height H width W: ..." as flags
        raise UsageError(str(e).replace("height ", "--height ").replace("width ", "--width ")) from None


def open_frames(args, cfg: Config, *, skip: int = 0):
    """The frames to play but the first `skip` (those a resumed run has played), their count (None if unknown) and
    their frame rate (None if the input states none). The first frame is read and checked here (check_first_frame),
    so that bad input fails before anything is written."""
    inputs = [flags for flags, given in (("--left/--right", args.left or args.right), ("--source", args.source),
                                          ("--video", args.video),
                                          ("--left-video/--right-video", args.left_video or args.right_video))
              if given]
    if len(inputs) > 1:
        raise UsageError(f"give one input, not {' and '.join(inputs)}")
    if args.source:
        frames = open_source(args.source, frames=args.frames, height=cfg.height, width=cfg.width,
                             max_disp=cfg.max_disp, seed=cfg.seed)
    elif args.video or (args.left_video and args.right_video):
        frames = StereoVideo(args.video, left=args.left_video, right=args.right_video, layout=args.layout,
                             half=args.half, swap=args.swap, start=args.start, end=args.end, stride=args.stride)
    elif args.left and args.right:
        frames = folder(args.left, args.right, args.gt, gt_format=args.gt_format, gt_scale=args.gt_scale)
    else:
        raise UsageError("no input: give --left and --right, or --source, --video, or --left-video and --right-video")
    defaults = run_defaults()
    video_flags = [k for k in VIDEO_ARGS if getattr(args, k) != defaults[k]]
    if video_flags and not isinstance(frames, StereoVideo):
        raise UsageError(f"--{video_flags[0]}: for video input (--video, or --left-video and --right-video)")
    fps = frames.fps if isinstance(frames, StereoVideo) else None
    if args.repeat:
        if isinstance(frames, StereoVideo):
            raise UsageError("--repeat: for image pairs; a video would be held whole in memory")
        frames = repeat(frames, args.repeat)
    frames = after(frames, skip)
    total = (len(frames) if hasattr(frames, "__len__") else 0) or None
    if args.frames is not None and not args.source:  # open_source applies --frames itself
        rest = max(0, args.frames - skip)
        frames, total = itertools.islice(frames, rest), rest if total is None else min(total, rest)
    frames = iter(frames)
    first = next(frames, None)
    if first is None:
        where = args.source or args.left or args.video or args.left_video
        raise UsageError(f"{where}: no frames" + (f" after the {skip} that {args.out} holds: the run is complete"
                                                   if skip else ""))
    check_first_frame(first, cfg)
    return itertools.chain([first], frames), total, fps


def after(frames, n: int):
    """frames without the first n, loading none of them where the input allows."""
    if n == 0:
        return frames
    if isinstance(frames, StereoVideo):
        return frames.after(n)
    if isinstance(frames, (FrameSequence, list)):
        return FrameSequence(max(0, len(frames) - n), lambda i: frames[i + n])
    return itertools.islice(frames, n, None)


def check_first_frame(frame, cfg: Config) -> None:
    """Refuse a max_disp wider than the images. Warn where the views look unrectified (the right view offset
    vertically, by phase correlation) or else swapped (most of StereoSGBM's matches, searched from -D to D, at
    negative disparity); both at the network's input size."""
    width = frame.left.shape[1]
    if cfg.max_disp is not None and cfg.max_disp > width:
        raise UsageError(f"--max-disp {cfg.max_disp}: above the images' width ({width} px)")
    small = resize_frame(frame, cfg.height, cfg.width)
    grey = [cv2.cvtColor(v, cv2.COLOR_RGB2GRAY).astype(np.float64) for v in (small.left, small.right)]
    (_, dy), peak = cv2.phaseCorrelate(grey[0], grey[1], cv2.createHanningWindow(grey[0].shape[::-1], cv2.CV_64F))
    if abs(dy) > 1 and peak > 0.05:   # a peak, not noise (a blank frame's is 0); then the matches below say nothing
        warnings.warn(f"the first frame's views look unrectified: the right view is {dy:+.1f} px off the left "
                      f"vertically (phase correlation, at {cfg.height}x{cfg.width})", stacklevel=2)
        return
    reach = min(network_max_disp(cfg, width), cfg.width // 4)
    if reach >= 4 and cfg.width >= 64:   # the right view shifted by reach: disparities -reach..reach as 0..2 reach
        disp = sgbm(small.left[:, :-reach], small.right[:, reach:], max_disp=2 * reach - 1) - reach
        if (negative := np.mean(disp < -0.5)) > 0.5:
            warnings.warn(f"the first frame's views look swapped: {100 * negative:.0f} % of StereoSGBM's matches are "
                          "at negative disparity; for a video, --swap puts the right view first", stacklevel=2)








def write_summary(path: Path, rows: list[dict], *, cfg: Config, method: str, session, interrupted: bool) -> None:
    """summary.json: the rows' means (osn.record.summary) and what made them."""
    device = cfg.device if method == "osn" else "cpu (OpenCV)"
    if method == "osn" and device.startswith("cuda"):
        device = f"{device} ({torch.cuda.get_device_name(torch.device(device))})"
    record.write_summary(path, rows, {
        "method": method, "interrupted": interrupted, "frames_seen": session.frames_seen if session else None,
        "config": dataclasses.asdict(cfg),
        "versions": {"osn": osn.__version__, "torch": torch.__version__, "numpy": np.__version__,
                     "opencv": cv2.__version__},
        "device": device, "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
    })
