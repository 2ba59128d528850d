"""What each adaptation mode (Config.adapt) costs in accuracy and gains in speed, on the built-in sources.

    python benchmarks/adapt_modes.py --sources driving,seasons --frames 300 --height 128 --width 256

Each mode starts from the same random weights (seed 0) on the same video (driving: `frames` frames; seasons:
frames / 3 per condition, spring then dawn then night). The table gives the error over the whole video and over its
last 10 % (the error "after N frames"): end-point error and bad-3px on the dense ground truth, and the mean seconds
per frame (data, forward, loss, backward, update; metrics included) with frames per second. A mode written
`full+amp` runs with Config.amp (bfloat16 autocast of the network).
"""
from __future__ import annotations

import argparse
import datetime

import torch

from osn import Config, Session, record, run_online
from osn.data import open_source
from osn.record import markdown

COLUMNS = ("source", "mode", "EPE", "bad-3px %", "EPE last 10%", "bad-3px last 10%", "s/frame", "frames/s",
           "updates")


def run_mode(source: str, mode: str, *, frames: int, height: int, width: int, seed: int) -> dict:
    adapt, _, extra = mode.partition("+")
    cfg = Config(height=height, width=width, adapt=adapt, amp=extra == "amp", seed=seed)
    count = frames // 3 if source == "seasons" else frames
    video = open_source(source, frames=count, height=height, width=width, seed=seed)
    session = Session.create(cfg)
    with record.Recorder(total=len(video), desc=f"{source} {mode}") as recorder:
        for r in run_online(session, video):
            recorder.add(record.frame_row(r))
    keys = ("epe", "bad3", "seconds")
    whole, last = record.means(recorder.rows, keys), record.means(record.last(recorder.rows), keys)
    return {"source": source, "mode": mode, "EPE": whole["epe"], "bad-3px %": whole["bad3"],
            "EPE last 10%": last["epe"], "bad-3px last 10%": last["bad3"], "s/frame": whole["seconds"],
            "frames/s": 1 / whole["seconds"], "updates": session.updates}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sources", default="driving,seasons", help="built-in sources, comma separated")
    p.add_argument("--modes", default="full,mad,every:2,every:4,none,full+amp", help="Config.adapt values, comma "
                   "separated; +amp: with bfloat16 autocast")
    p.add_argument("--frames", type=int, default=300, help="frames per video (seasons: split over its 3 conditions)")
    p.add_argument("--height", type=int, default=128)
    p.add_argument("--width", type=int, default=256)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, help="torch CPU threads (default: torch's)")
    args = p.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    rows = [run_mode(source, mode, frames=args.frames, height=args.height, width=args.width, seed=args.seed)
            for source in args.sources.split(",") for mode in args.modes.split(",")]
    print(f"torch {torch.__version__}, cpu, {torch.get_num_threads()} threads, {args.height}x{args.width}, "
          f"{args.frames} frames, {datetime.datetime.now().astimezone().isoformat(timespec='seconds')}\n")
    print(markdown(rows, COLUMNS), end="")


if __name__ == "__main__":
    main()
