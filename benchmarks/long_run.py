"""Whether a long `osn run` stays flat: the process's resident memory and the seconds per frame over thousands of
frames, at the start of the run and at its end.

    OMP_NUM_THREADS=1 python benchmarks/long_run.py --frames 5000 --threads 1 --json long_run.json

It runs the CLI's own loop in this process (osn.cli.run, with every output it writes: the 16-bit PNGs, metrics.csv,
disparity.mp4, the periodic checkpoint) on the built-in random-dot video at 64x128, and after each frame's outputs
are written records the resident set size (VmRSS of /proc/self/status; where there is none, the peak from
resource.getrusage) and the wall-clock seconds since the previous frame (the first frame: its own, without the
run's start-up). The table gives both means over windows of
a twentieth of the run, from its first window to its last; a flat run has the same numbers at both ends. --json
writes the per-frame curves and the start and end means.
"""
from __future__ import annotations

import argparse
import datetime
import json
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from osn.cli import parser, run
from osn.record import markdown, plain, table_record
from osn.report import machine as report_machine

COLUMNS = ("frames", "RSS (MiB)", "s/frame")


def rss_mib() -> float:
    """The resident set size now, MiB (the peak so far where /proc is absent)."""
    status = Path("/proc/self/status")
    if status.is_file():
        for line in status.read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2 ** 20 if sys.platform == "darwin" else peak / 1024   # bytes on macOS, KiB elsewhere


def measure(frames: int, *, height: int, width: int, out: Path, extra: list[str]) -> dict[str, list[float]]:
    """Per-frame RSS (MiB) and seconds of an `osn run` on random dots, measured after each frame's outputs."""
    curves, last = {"rss_mib": [], "seconds": []}, None

    def on_frame(result) -> None:
        nonlocal last
        now = time.perf_counter()
        curves["rss_mib"].append(rss_mib())
        curves["seconds"].append(result.seconds if last is None else now - last)   # the first: not the start-up
        last = now

    args = parser().parse_args(["run", "--source", "random_dot", "--frames", str(frames), "--height", str(height),
                                "--width", str(width), "--out", str(out), "--overwrite", "--quiet", *extra])
    if run(args, on_frame=on_frame) != 0:
        raise SystemExit("osn run stopped before its end")
    return curves


def windows(curves: dict[str, list[float]], parts: int = 20) -> list[dict]:
    """The curves' means over `parts` consecutive windows of frames (fewer for a short run)."""
    n = len(curves["seconds"])
    edges = np.linspace(0, n, min(parts, n) + 1).round().astype(int)
    return [{"frames": f"{a + 1}-{b}", "RSS (MiB)": float(np.mean(curves["rss_mib"][a:b])),
             "s/frame": float(np.mean(curves["seconds"][a:b]))} for a, b in zip(edges[:-1], edges[1:])]


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=5000)
    p.add_argument("--height", type=int, default=64)
    p.add_argument("--width", type=int, default=128)
    p.add_argument("--threads", type=int, help="torch CPU threads (default: torch's)")
    p.add_argument("--checkpoint-every", type=int, default=1000, help="osn run's --checkpoint-every (1000)")
    p.add_argument("--out", help="osn run's output folder (default: a temporary one, removed at the end)")
    p.add_argument("--json", metavar="FILE", help="also write the curves and the start and end means here")
    args = p.parse_args(argv)
    if args.frames < 1:
        p.error("--frames: at least 1")
    if args.threads:
        torch.set_num_threads(args.threads)
    extra = ["--checkpoint-every", str(args.checkpoint_every)]
    with tempfile.TemporaryDirectory() as tmp:
        curves = measure(args.frames, height=args.height, width=args.width, out=Path(args.out or tmp), extra=extra)
    table = windows(curves)
    start, end = table[0], table[-1]
    print(f"torch {torch.__version__}, cpu, {torch.get_num_threads()} threads, {args.height}x{args.width}, "
          f"{args.frames} frames, {datetime.datetime.now().astimezone().isoformat(timespec='seconds')}\n")
    print(markdown(table, COLUMNS))
    print(f"start (frames {start['frames']}): {start['RSS (MiB)']:.1f} MiB, {start['s/frame']:.4f} s/frame; "
          f"end (frames {end['frames']}): {end['RSS (MiB)']:.1f} MiB, {end['s/frame']:.4f} s/frame")
    if args.json:
        record = speed_record(curves, size=(args.height, args.width), threads=torch.get_num_threads(),
                              date=datetime.datetime.now().astimezone().isoformat(timespec="seconds"))
        Path(args.json).write_text(json.dumps(plain(record), indent=1) + "\n")


def speed_record(curves: dict[str, list[float]], *, size, threads: int, date: str) -> dict:
    """The run as a speed file of osn report (osn.report.read_speed: title, machine, tables), with the start and end
    windows and the per-frame curves beside them."""
    table = windows(curves)
    return {"title": f"Long run: {len(curves['seconds'])} frames of random dots at {size[0]}x{size[1]}",
            "command": "python benchmarks/long_run.py " + " ".join(sys.argv[1:]), "date": date,
            "machine": {**report_machine(), "device": "cpu", "threads": threads},
            "tables": {"windows": table_record(table, COLUMNS)}, "threads": threads,
            "start": table[0], "end": table[-1], **curves}


if __name__ == "__main__":
    main()
