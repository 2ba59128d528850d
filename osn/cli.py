"""`osn run`: learn online on a stereo video and write its disparities, per-frame metrics and a summary.

The Config flags (--height, --lr, --no-lstm, ...) are generated from the dataclass, with its comments as help.
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import datetime
import inspect
import itertools
import json
import math
import re
import sys
import types
import typing
from pathlib import Path

import cv2
import numpy as np
import torch
from tqdm import tqdm

import osn
from .baselines import run_sgbm
from .config import ARCHITECTURE, PRESETS, Config
from .data import SPECS, DataError, folder, open_source, repeat, write_kitti_png
from .metrics import column_means
from .online import FrameResult, Session, load_checkpoint, run_online, save_checkpoint
from .plot import colorize_disparity

RESULTS = ("metrics.csv", "summary.json")


class UsageError(Exception):
    """Bad command line or input: main prints it as one line and exits 2."""


def field_help() -> dict[str, str]:
    """Each Config field's trailing comment in osn/config.py."""
    source = inspect.getsource(Config)
    return dict(re.findall(r"^\s+(\w+):[^=#\n]+=[^#\n]+#\s*(.+)$", source, flags=re.M))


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
    top = argparse.ArgumentParser(prog="osn", description=osn.__doc__)
    commands = top.add_subparsers(dest="command", required=True)
    p = commands.add_parser("run", help="learn online on a stereo video", description=__doc__)
    data = p.add_argument_group("input")
    data.add_argument("--left", metavar="L", help="left images: a folder (sorted by name), a glob or one file")
    data.add_argument("--right", metavar="R", help="right images, as --left")
    data.add_argument("--source", metavar="SPEC", help=" | ".join(SPECS))
    data.add_argument("--gt", metavar="G", help="ground-truth disparities for --left/--right, as --left")
    data.add_argument("--gt-format", choices=("kitti", "png", "pfm", "npy"), help="default: from the extension")
    data.add_argument("--gt-scale", type=float, default=1.0, metavar="S",
                      help="png ground truth: disparity = value / scale (1)")
    data.add_argument("--repeat", type=int, metavar="N",
                      help="each frame of the input N times in a row: a pair as an N-frame video (§5.3)")
    data.add_argument("--frames", type=int, metavar="N", help="stop after N frames (--source seasons: N per condition)")
    run = p.add_argument_group("run")
    run.add_argument("--preset", choices=sorted(PRESETS), default="cpu", help="the config to start from (cpu)")
    run.add_argument("--method", choices=("osn", "sgbm"), default="osn",
                     help="osn (default), or sgbm: OpenCV's baseline, no learning")
    run.add_argument("--checkpoint", metavar="IN", help="continue from this osn checkpoint")
    run.add_argument("--save-checkpoint", metavar="OUT", help="save the session here at the end")
    run.add_argument("--out", required=True, metavar="DIR",
                     help="output folder: disp/NNNNNN.png, metrics.csv, summary.json, preview.png")
    run.add_argument("--overwrite", action="store_true", help="replace the results already in --out")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    add_config_flags(p)
    p.add_argument("--no-backprop", dest="adapt", action="store_const", const="none", default=argparse.SUPPRESS,
                   help="the paper's 'without backprop' (ablation types 1, 3): --adapt none")
    return top


def main(argv: list[str] | None = None) -> int:
    try:
        args = parser().parse_args(argv)
    except SystemExit as e:  # argparse: --help, or a malformed command line (its message is already printed)
        return int(e.code or 0)
    try:
        return run(args)
    except (UsageError, DataError) as e:
        print(f"osn: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\nosn: interrupted before the first frame", file=sys.stderr)
        return 130


def run(args: argparse.Namespace) -> int:
    out = check_out(args)
    cfg, overrides = configure(args)
    frames, total = open_frames(args, cfg)
    session = load_checkpoint(args.checkpoint, **overrides) if args.checkpoint else (
        Session.create(cfg) if args.method == "osn" else None)
    results = run_online(session, frames) if session else run_sgbm(cfg, frames)
    (out / "disp").mkdir(parents=True, exist_ok=True)
    for stale in (out / "disp").glob("[0-9]" * 6 + ".png"):  # from the run --overwrite replaces
        stale.unlink()
    rows, code, last, failure = [], 0, None, None
    bar = tqdm(total=total, unit="frame", disable=args.quiet, dynamic_ncols=True)
    with open(out / "metrics.csv", "w", newline="") as f:
        writer = None
        try:
            for r in results:
                write_kitti_png(out / "disp" / f"{r.index:06d}.png", r.disp)
                row = metrics_row(r, with_loss=session is not None)
                if writer is None:
                    writer = csv.DictWriter(f, fieldnames=list(row), restval="", extrasaction="ignore")
                    writer.writeheader()
                writer.writerow(row)
                f.flush()
                rows.append(row)
                last = r.disp
                bar.update()
                bar.set_postfix(fps=f"{1 / max(r.seconds, 1e-9):.2f}", **running_loss(rows))
        except KeyboardInterrupt:
            code = 130
            print(f"\nosn: interrupted after {len(rows)} frames; writing what exists to {out}", file=sys.stderr)
        except DataError as e:  # a frame that fails to load midway: keep the frames before it, then report it
            failure = e
        finally:
            bar.close()
    if last is not None:
        cv2.imwrite(str(out / "preview.png"), cv2.cvtColor(colorize_disparity(last), cv2.COLOR_RGB2BGR))
    if session is not None:
        cfg = session.cfg
        if args.save_checkpoint:
            save_checkpoint(session, args.save_checkpoint)
    write_summary(out / "summary.json", rows, cfg=cfg, method=args.method, session=session, interrupted=code == 130)
    if failure is not None:
        raise failure
    return code


def check_out(args) -> Path:
    out = Path(args.out)
    held = [name for name in RESULTS if (out / name).exists()]
    if held and not args.overwrite:
        raise UsageError(f"{out}: already holds results ({', '.join(held)}); pass --overwrite or another --out")
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out}: exists and is not a folder")
    return out


def configure(args) -> tuple[Config, dict | None]:
    """preset < checkpoint's config < explicit flags. Returns the config and, with --checkpoint, the overrides
    to hand to load_checkpoint."""
    flags = {f.name: getattr(args, f.name) for f in dataclasses.fields(Config) if hasattr(args, f.name)}
    try:
        cfg, overrides = PRESETS[args.preset].replace(**flags), None
    except ValueError as e:  # Config's own check of a value (adapt, upsample)
        raise UsageError(f"--{e}") from None
    if args.checkpoint:
        if args.method != "osn":
            raise UsageError("--checkpoint: only --method osn learns; sgbm has no checkpoint")
        saved = read_checkpoint_config(args.checkpoint)
        if changed := saved.architecture_changes(flags):
            raise UsageError(f"{args.checkpoint}: --{changed[0].replace('_', '-')} would change the checkpoint's "
                             f"architecture ({changed[0]}={getattr(saved, changed[0])}); drop the flag")
        overrides = {k: v for k, v in flags.items() if k not in ARCHITECTURE}
        cfg = saved.replace(**overrides)
    if args.save_checkpoint and args.method != "osn":
        raise UsageError("--save-checkpoint: only --method osn learns; sgbm has no checkpoint")
    if args.save_checkpoint and not Path(args.save_checkpoint).resolve().parent.is_dir():
        raise UsageError(f"{args.save_checkpoint}: its folder does not exist")
    if cfg.device.startswith("cuda") and not torch.cuda.is_available():
        raise UsageError(f"device {cfg.device!r} (from --preset, --device or the checkpoint): torch sees no CUDA "
                         "GPU; pass --device cpu")
    if (cfg.height, cfg.width) != (near := cfg.nearest_size()):
        raise UsageError(f"--height {cfg.height} --width {cfg.width}: the network takes multiples of {4 * cfg.scale}; "
                         f"nearest valid size: --height {near[0]} --width {near[1]}")
    if cfg.max_disp is not None and cfg.max_disp <= 0:
        raise UsageError(f"--max-disp {cfg.max_disp}: must be positive")
    return cfg, overrides


def read_checkpoint_config(path) -> Config:
    if not Path(path).is_file():
        raise UsageError(f"{path}: no such checkpoint file")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
        missing = {"config", "model", "optimizer", "lstm", "frames_seen"} - set(ckpt)
    except Exception as e:  # any failure to unpickle means the same thing to the user
        raise UsageError(f"{path}: not an osn checkpoint ({type(e).__name__})") from None
    if missing:
        raise UsageError(f"{path}: not an osn checkpoint (lacks {', '.join(sorted(missing))})")
    try:
        return Config(**ckpt["config"])
    except TypeError as e:
        raise UsageError(f"{path}: not an osn checkpoint of this version ({e})") from None


def open_frames(args, cfg: Config):
    """The frames to play and their count (None if unknown). The first frame is read here, so that bad input
    fails before anything is written."""
    if args.source and (args.left or args.right):
        raise UsageError("give either --left and --right, or --source, not both")
    if args.source:
        frames = open_source(args.source, frames=args.frames, height=cfg.height, width=cfg.width,
                             max_disp=cfg.max_disp, seed=cfg.seed)
    elif args.left and args.right:
        frames = folder(args.left, args.right, args.gt, gt_format=args.gt_format, gt_scale=args.gt_scale)
    else:
        raise UsageError("no input: give --left and --right, or --source")
    if args.repeat:
        frames = repeat(frames, args.repeat)
    total = len(frames) if hasattr(frames, "__len__") else None
    if args.frames is not None and not args.source:  # open_source applies --frames itself
        frames = itertools.islice(frames, args.frames)
        total = args.frames if total is None else min(total, args.frames)
    frames = iter(frames)
    first = next(frames, None)
    if first is None:
        raise UsageError(f"{args.source or args.left}: no frames")
    return itertools.chain([first], frames), total


def metrics_row(r: FrameResult, *, with_loss: bool) -> dict:
    loss = {"loss": r.loss, **{f"loss_{k}": v for k, v in r.parts.items()}} if with_loss else {}
    return {"frame": r.index, "name": r.name, **loss, "status": r.status, "seconds": r.seconds, **r.metrics}


def running_loss(rows: list[dict]) -> dict:
    losses = [row["loss"] for row in rows[-10:] if math.isfinite(row.get("loss", math.nan))]
    return {"loss": f"{np.mean(losses):.4f}"} if losses else {}


def means(rows: list[dict]) -> dict[str, float | None]:
    """Mean of the finite values of every numeric column but the frame index (None where there is none: JSON)."""
    return {k: v if math.isfinite(v) else None for k, v in column_means(rows).items()}


def write_summary(path: Path, rows: list[dict], *, cfg: Config, method: str, session, interrupted: bool) -> None:
    last = rows[-max(1, math.ceil(len(rows) / 10)):] if rows else []
    device = cfg.device if method == "osn" else "cpu (OpenCV)"
    if method == "osn" and device.startswith("cuda"):
        device = f"{device} ({torch.cuda.get_device_name(torch.device(device))})"
    summary = {
        "frames": len(rows), "method": method, "interrupted": interrupted,
        "mean": means(rows), "mean_last_10pct": means(last),
        "frames_seen": session.frames_seen if session else None,
        "config": dataclasses.asdict(cfg),
        "versions": {"osn": osn.__version__, "torch": torch.__version__, "numpy": np.__version__,
                     "opencv": cv2.__version__},
        "device": device, "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
    }
    path.write_text(json.dumps(summary, indent=2) + "\n")
