"""Seconds, memory and FLOPs of one online step (forward + loss + backward + RMSProp) per adaptation mode, and where
the full step's time goes.

    python benchmarks/online_step.py --device cpu --sizes 128x256,256x512 --frames 12 --warmup 2

Two Markdown tables. The first has a row per size and mode: "forward" (prediction only, no autograd), "full"
(the paper's update of every weight, once the start-up aids, the matching prior and the coarse levels of the loss
pyramid, have faded out after Config.startup_frames updates: the steady state), "full+reference" (the same by the
reference path, Config.fast off: the feature volume built and convolved, contiguous layout), "full+prior" (the
first frames, while the aids are on: the prior costs a full-resolution warping-error volume), "mad" (one block per
frame), "every:4", "none" (prediction and loss), and "full+amp" (bfloat16 autocast). Seconds are the mean over the
timed frames (mad's and every:K's steps differ from frame to frame), FLOPs the mean over as many frames as a mode's
cycle has. Each row runs in a fresh process (with --smallest, a test run, all in this one), so that its peak memory
is its own: torch's peak allocation on CUDA, on CPU the process's peak RSS above its RSS when the row starts (the
peak reset there; the model, optimizer and frames count). The frames are random dots at the network size, D = width / 4 (64 at 128x256, 128 at 256x512). FLOPs are
FlopCounterMode's (convolutions and matmuls; elementwise ops are not counted).

The second table splits the full step into its parts, each run alone on the tensors that a real step gives it:
forward and backward seconds, GFLOP, the fraction of the measured matmul rate, and the MiB the part reads and
writes (its inputs, outputs and weights, a lower bound on its memory traffic) with the fraction of the measured
memory bandwidth (a large tensor copy) that it achieves. "volume + first 3D conv" also states the MiB of the
(2F, D/4+1, H/4, W/4) feature volumes that the reference path builds and the fast path never does.

With --json FILE both tables (unrounded; the "of ..." columns as fractions) and the machine's figures (osn.report's
machine record: versions, CPU, the instruction set of torch's CPU kernels; the device, threads, the matmul rate and the
bandwidth) also go to FILE, in the shape that `osn report --speed FILE` reads
(osn.report.write_speed).
"""
from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import datetime
import multiprocessing
import resource
import shlex
import statistics
import sys
import time

import torch
import torch.nn.functional as F
from torch.utils.flop_counter import FlopCounterMode

from osn import Config, Session, run_online
from osn.data import random_dot
from osn.record import markdown
from osn.loss import LossWeights, matching_prior_term, self_supervised_loss
from osn.online import network_max_disp, remember_good, to_input
from osn.report import cpu_name, machine as report_machine, write_speed
from osn.volume import soft_argmin, volume_conv

COLUMNS = ("size", "D", "mode", "s/frame", "frames/s", "peak memory (MiB)", "params", "GFLOP/frame", "GFLOP/s",
           "of matmul rate")
PART_COLUMNS = ("size", "part", "forward s", "backward s", "GFLOP", "of matmul rate", "MiB in+out",
                "of bandwidth")
MODES = ("forward", "full", "full+reference", "full+prior", "mad", "every:4", "none", "full+amp")
# how the tables print each column; --json keeps the values themselves ("of ..." columns as fractions)
FORMATS = {"s/frame": "{:.4g}", "frames/s": "{:.4g}", "peak memory (MiB)": "{:.0f}", "params": "{:,}",
           "GFLOP/frame": "{:.2f}", "GFLOP/s": "{:.2f}", "of matmul rate": "{:.1%}", "forward s": "{:.4f}",
           "backward s": "{:.4f}", "GFLOP": "{:.2f}", "MiB in+out": "{:.0f}", "of bandwidth": "{:.1%}"}


def random_dot_frames(n: int, cfg: Config, *, seed: int = 0) -> list:
    """n frames of osn's random-dot video at cfg's size, without their ground truth: the step is timed, not the
    metrics."""
    video = random_dot(frames=n, height=cfg.height, width=cfg.width, max_disp=network_max_disp(cfg, cfg.width),
                       seed=seed)
    return [dataclasses.replace(f, disp=None, valid=None, noc=None) for f in video]


def sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def mode_config(cfg: Config, mode: str) -> Config:
    """The config of a row: adapt from the mode's name; +amp: bfloat16 autocast; +reference: Config.fast off (the
    same computation by the reference path)."""
    adapt, _, extra = mode.partition("+")
    return cfg.replace(adapt="none" if adapt == "forward" else adapt, amp=extra == "amp", fast=extra != "reference")


def steady(session: Session) -> Session:
    """The session as after its start: the start-up aids (matching prior, coarse loss levels) faded out."""
    session.updates = session.cfg.startup_frames
    return session


def cycle(cfg: Config, session: Session) -> int:
    kind, every = cfg.schedule()
    return len(session.model.blocks()) if kind == "mad" else max(every, 1)


def measure_row(cfg: Config, mode: str, frames: int, warmup: int, threads: int | None) -> dict:
    """One row of the first table, in this (fresh) process."""
    if threads:
        torch.set_num_threads(threads)
    cfg = mode_config(cfg, mode)
    rss_before = reset_peak_rss()
    session = Session.create(cfg)
    if not mode.endswith("+prior"):
        steady(session)
    d = network_max_disp(cfg, cfg.width)
    video = random_dot_frames(warmup + frames, cfg)
    if cfg.device.startswith("cuda"):
        torch.cuda.reset_peak_memory_stats()
    if mode == "forward":
        model, seconds = session.model, []
        with torch.no_grad():
            for f in video:
                left, right = to_input(f.left, cfg), to_input(f.right, cfg)
                start = time.perf_counter()
                model(left, right, max_disp=d)
                sync(cfg.device)
                seconds.append(time.perf_counter() - start)
            with FlopCounterMode(display=False) as counter:
                model(left, right, max_disp=d)
        flops = counter.get_total_flops()
    else:
        results = list(run_online(session, video))
        assert all(r.status.split(" ")[0] in ("updated", "predicted") for r in results), [r.status for r in results]
        seconds = [r.seconds for r in results]
        n = cycle(cfg, session)
        with FlopCounterMode(display=False) as counter:
            list(run_online(session, random_dot_frames(n, cfg, seed=1)))
        flops = counter.get_total_flops() / n
    if cfg.device.startswith("cuda"):
        memory = torch.cuda.max_memory_allocated() / 2 ** 20
    else:
        memory = (peak_rss() - rss_before) / 2 ** 10
    return {"seconds": statistics.mean(seconds[warmup:]), "memory": memory, "flops": flops,
            "params": sum(p.numel() for p in session.model.parameters())}


def status_kib(key: str) -> int:
    with open("/proc/self/status") as f:
        return int(next(line for line in f if line.startswith(key + ":")).split()[1])


def reset_peak_rss() -> int:
    """Reset the process's peak RSS (Linux: clear_refs 5) and return the current RSS, KiB; where that is not
    possible, the peak so far (ru_maxrss), so that a row's peak above it is a lower bound."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return status_kib("VmRSS")
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def peak_rss() -> int:
    try:
        return status_kib("VmHWM")
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def timed(fn, device: str, repeats: int = 3, setup=tuple) -> float:
    """Best of `repeats` calls of fn(*setup()) after one warm-up; setup runs outside the timer."""
    fn(*setup())
    best = float("inf")
    for _ in range(repeats):
        args = setup()
        sync(device)
        start = time.perf_counter()
        fn(*args)
        sync(device)
        best = min(best, time.perf_counter() - start)
    return best


def mib(*tensors) -> float:
    return sum(t.numel() * t.element_size() for t in tensors if isinstance(t, torch.Tensor)) / 2 ** 20


def breakdown(cfg: Config, *, warmup: int) -> list[tuple[str, float, float, float, float, str]]:
    """The full step's parts, each alone on the inputs that a real step (after `warmup` frames) gives it:
    (part, forward s, backward s, FLOP of forward + backward, MiB in+out, note)."""
    session = steady(Session.create(cfg))
    d = network_max_disp(cfg, cfg.width)
    video = random_dot_frames(warmup + 1, cfg)
    list(run_online(session, video[:warmup]))
    model, dev = session.model, cfg.device
    left, right = to_input(video[-1].left, cfg), to_input(video[-1].right, cfg)
    m = model.match_net
    names = {"feature_net": "Feature-Net (both views)", "feature_lstm": "feature cLSTM",
             "match_net.enc0": "3D encoder, full volume (enc0)", "match_net.enc1": "3D encoder, 1/2 (enc1)",
             "match_net.enc2": "3D encoder, 1/4 (enc2)", "match_net.lstm": "bottleneck cLSTM (3D)",
             "match_net.dec1": "3D decoder, 1/2 (dec1)", "match_net.dec0": "3D decoder, full volume (dec0)",
             "match_net.project": "projection to cost"}
    captured = {}
    modules = dict(model.named_modules())
    def keep(key):
        def hook(module, args, output):
            captured[key] = (args, output)   # returns None: the output stays as it is
        return hook

    convex = model.upsampler is not None
    hooked = [*names, "match_net"] + (["upsampler"] if convex else [])
    hooks = [modules[k].register_forward_hook(keep(k)) for k in hooked]
    with torch.no_grad():
        out = model(left, right, max_disp=d)
    for hook in hooks:
        hook.remove()
    (ref, other, levels), cost = captured["match_net"]
    parts = [(names[k], modules[k], captured[k][0], [modules[k]], "") for k in names]
    parts.insert(2, ("volume + first 3D conv (fused)" if cfg.fast else "volume + first 3D conv (reference)",
                     lambda r, o: F.leaky_relu(volume_conv(r, o, levels, m.first, fused=cfg.fast), 0.1),
                     (ref, other), [m.first],
                     f"the reference's feature volumes: {2 * ref.numel() * levels * 2 * 4 / 2 ** 20:.0f} MiB"))
    parts += [
        (f"upsampling (convex{', guided' if model.upsampler.guide else ''}) + soft-argmin",
         lambda c, f, im, oth: model.scale * soft_argmin(model.upsampler(c, f, im, oth)),
         captured["upsampler"][0], [model.upsampler], "") if convex else
        ("upsampling (bilinear) + soft-argmin", lambda c: model.scale * soft_argmin(
            F.interpolate(c, size=left.shape[2:], mode="bilinear", align_corners=False)), (cost,), [], ""),
        ("loss (photometric + smoothness)", lambda dl, dr: self_supervised_loss(
            left, right, {"disp_left": dl, "disp_right": dr}, LossWeights.of(cfg), fade=0.0)[0],
         (out["disp_left"], out["disp_right"]), [], "both views"),
        ("matching prior (first frames only)", lambda c: matching_prior_term(
            c, left, right, temperature=cfg.prior_temperature, step=cfg.scale), (out["cost"],), [], ""),
    ]
    rows = []
    for name, fn, inputs, weights, note in parts:
        leaves = [t.detach().clone().requires_grad_(t.is_floating_point() and t.dim() > 1) for t in inputs
                  if isinstance(t, torch.Tensor)]
        call = (lambda fn=fn, leaves=leaves: fn(*leaves))
        y = call()
        grad = torch.randn_like(y) if y.dim() else torch.ones_like(y)
        forward = timed(call, dev)
        backward = timed(lambda y: y.backward(grad), dev, setup=lambda: (call(),))   # the graph made untimed
        with FlopCounterMode(display=False) as counter:
            call().backward(grad)
        params = [p for mod in weights for p in mod.parameters()]
        rows.append((name, forward, backward, counter.get_total_flops(), mib(*leaves, y, *params), note))
    opt = session.optimizer
    rows.append(("RMSProp step + guard's copy", timed(lambda: (remember_good(session), opt.step()), dev), 0.0, 0.0,
                 4 * mib(*model.parameters()), "weights, mean squares, gradients, copy"))
    return rows


def matmul_rate(device: str, *, n: int, repeats: int = 3) -> float:
    """This machine's float32 matmul FLOP/s, best of `repeats` n x n @ n x n products."""
    a, b = torch.randn(n, n, device=device), torch.randn(n, n, device=device)
    return 2 * n ** 3 / timed(lambda: torch.mm(a, b), device, repeats)


def bandwidth(device: str, *, mib_size: int) -> float:
    """Bytes/s of a large float32 tensor copy (read + write)."""
    src = torch.randn(mib_size * 2 ** 18, device=device)
    dst = torch.empty_like(src)
    return 2 * src.numel() * 4 / timed(lambda: dst.copy_(src), device)


def device_name(device: str) -> str:
    return torch.cuda.get_device_name(torch.device(device)) if device.startswith("cuda") else cpu_name()


def table(columns, rows: list[dict]) -> str:
    """Rows of values as a Markdown table (osn.experiments.markdown), each cell in its column's FORMATS."""
    return markdown([{c: FORMATS.get(c, "{}").format(row[c]) for c in columns} for row in rows],
                    columns).rstrip("\n")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    p.add_argument("--sizes", default="128x256,256x512", help="HxW at network resolution, comma separated")
    p.add_argument("--modes", default=",".join(MODES), help=f"rows of the first table ({', '.join(MODES)})")
    p.add_argument("--frames", type=int, default=12, help="timed frames per row (the mean is reported)")
    p.add_argument("--warmup", type=int, default=2, help="untimed frames before them")
    p.add_argument("--threads", type=int, help="torch CPU threads (default: torch's)")
    p.add_argument("--smallest", action="store_true", help="a test run: one tiny size (32x128, 2 frames, 1 warm-up), "
                   "every row in this process, the machine's rates on smaller operands")
    p.add_argument("--json", metavar="FILE", help="also write both tables and the machine's figures here (the shape "
                                                   "osn report --speed reads: osn.report.write_speed)")
    args = p.parse_args(argv)
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        p.error(f"--device {args.device}: torch sees no CUDA GPU")
    if args.threads:
        torch.set_num_threads(args.threads)
    matmul_n, copy_mib = 2048, 256
    if args.smallest:
        args.sizes, args.frames, args.warmup, matmul_n, copy_mib = "32x128", 2, 1, 512, 32
    modes = args.modes.split(",")
    if unknown := set(modes) - set(MODES):
        p.error(f"--modes: unknown {', '.join(sorted(unknown))}; valid: {', '.join(MODES)}")
    sizes = [tuple(int(v) for v in s.split("x")) for s in args.sizes.split(",")]

    rows, part_rows = [], []
    peak = matmul_rate(args.device, n=matmul_n)
    spawn = multiprocessing.get_context("spawn")
    for h, w in sizes:
        cfg = Config(height=h, width=w, max_disp=w // 4, device=args.device)
        for mode in modes:
            if args.smallest:
                r = measure_row(cfg, mode, args.frames, args.warmup, args.threads)
            else:
                with concurrent.futures.ProcessPoolExecutor(1, mp_context=spawn) as pool:
                    r = pool.submit(measure_row, cfg, mode, args.frames, args.warmup, args.threads).result()
            rows.append((f"{h}x{w}", network_max_disp(cfg, w), mode, r))
        part_rows += [(f"{h}x{w}", *part) for part in breakdown(cfg, warmup=args.warmup)]
    peak = max(peak, matmul_rate(args.device, n=matmul_n))                 # the rate before or after the rows
    memory_rate = bandwidth(args.device, mib_size=copy_mib)

    mode_table = [dict(zip(COLUMNS, (size, d, mode, r["seconds"], 1 / r["seconds"], r["memory"], r["params"],
                                     r["flops"] / 1e9, r["flops"] / r["seconds"] / 1e9,
                                     r["flops"] / r["seconds"] / peak))) for size, d, mode, r in rows]
    part_table = [dict(zip(PART_COLUMNS, (size, name + (f" ({note})" if note else ""), fwd, bwd, flops / 1e9,
                                          flops / (fwd + bwd) / peak, size_mib,
                                          size_mib * 2 ** 20 / (fwd + bwd) / memory_rate)))
                  for size, name, fwd, bwd, flops, size_mib, note in part_rows]
    date = datetime.datetime.now().astimezone().isoformat(timespec="seconds")
    print(f"torch {torch.__version__}, {args.device}: {device_name(args.device)}, {torch.get_num_threads()} threads, "
          f"{date}")
    print(f"float32 matmul ({matmul_n}x{matmul_n} @ {matmul_n}x{matmul_n}, the better of before and after the rows): "
          f"{peak / 1e9:.1f} GFLOP/s; "
          f"memory bandwidth ({copy_mib} MiB copy): {memory_rate / 1e9:.1f} GB/s\n")
    print(table(COLUMNS, mode_table))
    print("\nWhere the full step's time goes (each part alone; forward + backward):\n")
    print(table(PART_COLUMNS, part_table))
    if args.json:
        machine = {**report_machine(), "device": args.device, "device name": device_name(args.device),
                   "threads": torch.get_num_threads(), "float32 matmul GFLOP/s": peak / 1e9,
                   "memory bandwidth GB/s": memory_rate / 1e9}
        command = shlex.join(["python", "benchmarks/online_step.py", *(sys.argv[1:] if argv is None else argv)])
        write_speed(args.json, title="One online step (benchmarks/online_step.py)", command=command, date=date,
                    machine=machine, tables={"modes": (COLUMNS, mode_table), "parts": (PART_COLUMNS, part_table)})


if __name__ == "__main__":
    main()
