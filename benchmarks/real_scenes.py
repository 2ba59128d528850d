"""One configuration scored on every real scene of the shared data at once, so that a change is judged on all of them.

    python benchmarks/real_scenes.py --preset cpu --frames 100 --json out/real_scenes.json
    python benchmarks/real_scenes.py --preset paper --set census=0.5 --scenes tsukuba,kitti --kitti-frames 10
    python benchmarks/real_scenes.py --merge a.json b.json --json all.json   # runs split over processes, as one
    python benchmarks/real_scenes.py --scenes tsukuba --map subpixel=0 --json a.json   # and a+subpixel=0.json

- KITTI raw drives (<data>/kitti_raw): osn learns online on each drive, played once (--passes 2: forward, then
  backward). They carry no ground truth, so the scores are the photometric error (osn.experiments.
  photometric_error) and, as a diagnostic that nothing learns from, EPE, bad-tau and D1 against a pseudo ground truth:
  8-path SGBM at full resolution where its left and right maps agree (osn.baselines.sgbm_pseudo_gt). That pseudo
  ground truth is SGBM's own, so it flatters SGBM and leaves out what SGBM cannot match. osn's row is the mean over
  the last pass, with D1 also on the pseudo ground truth's "objects" alone (off_row: off their row's median), and
  the D1 of the net the last pass left played over the drive once more, learning no more ("frozen": a net that has
  learnt to match scores about what it scored learning; one that fits the frames it has just seen, far worse); a
  second table gives each pass's means and spread over its frames (does a long run improve steadily, or drift?), and
  the JSON every frame.
- Middlebury scenes with ground truth (<data>/middlebury) and SceneFlow pairs (<data>/sceneflow): each pair repeated
  as a --frames video (§5.4's protocol, osn.experiments.scene_config: the scene's aspect ratio at --height and its
  disparity range); osn's row is the mean over the last 10 % of the repeats, at the ground truth's size.
SGBM (osn.baselines.sgbm at the network's input size) is scored on the same frames the same way.
With --seeds N, osn runs from N random initializations (seed, seed + 1, ...): a row per scene and seed, and a table
against SGBM: per scene osn's mean over the seeds and their spread, SGBM's, the gap, whether osn is ahead, and the
count and mean gap over the scenes (bad-1px on the scenes with ground truth, D1 on KITTI's pseudo ground truth).
With --maps DIR, one figure per scene (DIR/<scene>.png): the last frame osn saw, its map and SGBM's (and the
ground truth or the pseudo ground truth); drawn from the datasets, so not for publishing.
With --map FIELD=VALUE[,...] (repeatable; the map's fields, osn.config.MAP_FIELDS: the occlusion fill, the weighted
median, the sub-pixel step), each scored frame's map is also made again at those values from the net's raw outputs
of the same learning (the map's steps leave it alone) and scored: one more record per --map, the one a run at those
values would write (its s/frame left empty), with --json beside it as <stem>+<FIELD=VALUE,...>.json, for --compare.
With --merge, nothing runs: the --json files of runs that differ only in their scenes or seeds (a long run split
over processes, one thread each) become one record, its tables made from all their rows.
With --compare BASE OTHER, nothing runs: two records (runs or merges) of one protocol on one machine at two
configurations, paired by scene and seed: OTHER - BASE on each scene's measure, the pairs OTHER is better on with a
two-sided sign test, and per scene both seeds' means against SGBM (how many scenes each is ahead on, the mean gap).
Each scene's score goes to stderr, one line, as soon as it is made; the tables go to stdout (Markdown) at the end
and, with --json, to a file: {"title", "machine", "config", "tables":
{"real_scenes": {"columns", "rows"}, "kitti_passes": {...}}, "kitti_frames": {"columns", "rows"}} (the shape that
`osn report --speed` reads; the frames stay out of its tables).
"""
from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import math
import shlex
import sys
import time
import types
import typing
from pathlib import Path

import numpy as np
import torch

from osn.baselines import sgbm_pseudo_gt
from osn.config import MAP_FIELDS, PRESETS, Config
from osn.data import FrameSequence, middlebury, repeat, sceneflow
from osn.errors import UsageError
from osn.experiments import Run, kitti_sequences, photometric_error, run_osn, run_sgbm, scene_config
from osn.loss import LossWeights
from osn.metrics import disparity_metrics, frame_metrics, to_resolution
from osn.online import Session, make_map, to_input
from osn.plot import image_row
from osn.record import last, markdown, plain, table_record
from osn.report import machine as report_machine

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
KITTI_MAX_DISP = 192          # px at KITTI's full width: the usual search range on KITTI (nearer than ~2 m: none)
METRICS = {"photo": "photo", "EPE": "epe", "bad-1 %": "bad1", "bad-3 %": "bad3", "D1 %": "d1"}
OFF_ROW = 3.0                 # px at the frame's size: KITTI's "objects", off their row's median by more (off_row)
COLUMNS = ["scene", "kind", "seed", "size", "frames", "ground truth"] + [f"{m} {k}" for m in ("osn", "sgbm")
                                                                  for k in METRICS] + ["osn s/frame"] + \
          [f"{m} D1 objects %" for m in ("osn", "sgbm")] + ["osn D1 frozen %"]


class BadInput(Exception):
    """A command line or a file this benchmark cannot use: one line on stderr, exit status 2."""


def parse_set(items: list[str], flag: str = "--set", fields=None) -> dict:
    """field=value pairs -> Config fields (of `fields`, default all), each value parsed as its field's type (None:
    "none")."""
    hints, out = typing.get_type_hints(Config), {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or name not in hints or fields is not None and name not in fields:
            raise BadInput(f"{flag} {item!r}: expected field=value with a field of "
                           f"{'osn.config.Config' if fields is None else ', '.join(fields)}")
        kind = hints[name]
        if isinstance(kind, types.UnionType) or typing.get_origin(kind) is typing.Union:
            if text.lower() == "none":
                out[name] = None
                continue
            kind = next(t for t in typing.get_args(kind) if t is not type(None))
        try:
            out[name] = text.lower() in ("1", "true", "yes") if kind is bool else kind(text)
        except ValueError:
            raise BadInput(f"{flag} {item!r}: {name} takes {kind.__name__} values") from None
    return out


def make_config(preset: str, changes: dict, height: int | None) -> Config:
    if preset not in PRESETS:
        raise BadInput(f"--preset {preset!r}: not one of {', '.join(PRESETS)}")
    cfg = PRESETS[preset].replace(**changes)
    if height:
        cfg = cfg.replace(height=height, width=cfg.width * height / cfg.height)
        cfg = cfg.replace(**dict(zip(("height", "width"), cfg.nearest_size())))
    return cfg


def summary(run, *, last: int | None) -> dict:
    """Each metric's mean over the run's last `last` frames (None: its last 10 %, as the notebooks score)."""
    return {k: run.tail(key) if last is None else run.mean(key, -last) for k, key in METRICS.items()}


def row(scene: str, kind: str, cfg: Config, frames: int, truth: str, osn_run, sgbm_run, *, last=None,
        variant: dict | None = None) -> dict:
    """The scene's row of the table; also one line on stderr as soon as it is made (a --map's variant named after
    the seed), so that a long run shows each scene's score without waiting for the tables at its end."""
    mine, theirs = summary(osn_run, last=last), summary(sgbm_run, last=len(sgbm_run.rows))
    out = {"scene": scene, "kind": kind, "seed": cfg.seed, "size": f"{cfg.height}x{cfg.width}", "frames": frames,
           "ground truth": truth,
           **{f"osn {k}": v for k, v in mine.items()}, **{f"sgbm {k}": v for k, v in theirs.items()},
           "osn s/frame": osn_run.mean("seconds"), "osn D1 objects %": None, "sgbm D1 objects %": None,
           "osn D1 frozen %": None}
    m = measure(kind)
    note = f" [{noted(variant)}]" if variant else ""
    print(f"{scene} seed {cfg.seed}{note}: osn {m} {out[f'osn {m}']:.4g}, SGBM {out[f'sgbm {m}']:.4g}", file=sys.stderr,
          flush=True)
    return out


def measure(kind: str) -> str:
    """A scene's measure against SGBM: D1 on KITTI's pseudo ground truth, bad-1px where there is ground truth."""
    return "D1 %" if kind == "kitti raw" else "bad-1 %"


def remap(run, variants: list[dict], frames) -> list[Run]:
    """For each of variants (values of MAP_FIELDS, the rest the run's session's config), the maps of `frames`
    ((index, frame) pairs of frames an osn run kept; each loaded once for all variants, none held) made again from
    the net's raw outputs (osn.online.make_map) and scored as the run scored them: the maps a run at it would have
    made, as the learning is the same. A Run of those frames' rows each, their seconds nan (the map's steps are not timed: a --map's
    table leaves "osn s/frame" empty)."""
    if not variants:
        return []
    cfgs = [run.session.cfg.replace(**v) for v in variants]
    weights, rows, disps = LossWeights.of(cfgs[0]), [[] for _ in cfgs], [{} for _ in cfgs]   # MAP_FIELDS leave
    for i, frame in frames:                                                      # the loss and the size alone
        views = (frame.left, frame.right)
        inputs = tuple(to_input(v, cfgs[0]) for v in views)
        for cfg, out, kept in zip(cfgs, rows, disps):
            kept[i] = to_resolution(make_map(cfg, *run.raws[i], inputs, views, weights), frame.left.shape[:2])
            out.append({**run.rows[i], **frame_metrics(kept[i], frame), "photo": photometric_error(frame, kept[i]),
                        "seconds": math.nan})
    return [Run(run.method, r, d) for r, d in zip(rows, disps)]


def noted(variant: dict) -> str:
    """A --map's values, as the title and the stderr lines name them."""
    return f"the map at {', '.join(f'{k}={v}' for k, v in variant.items())}"


def played(i: int, n: int) -> int:
    """The frame shown at step i when an n-frame drive is played forward, then backward, and so on."""
    return i % n if (i // n) % 2 == 0 else n - 1 - i % n


def draw(maps: Path | None, name: str, frame, osn_disp, sgbm_disp, truth: str) -> None:
    """The figure of --maps: the frame's left view, osn's and SGBM's maps, the ground truth (unknown pixels black)."""
    if maps is None:
        return
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    gt = np.where(frame.valid, frame.disp, np.nan) if frame.valid is not None else frame.disp
    images = {frame.name: frame.left, "osn": osn_disp, "StereoSGBM": sgbm_disp, truth: gt}
    fig, axes = plt.subplots(2, 2, figsize=(12, 12 * frame.left.shape[0] / frame.left.shape[1] + 0.8))
    image_row(images, axes=axes, reference=truth)
    maps.mkdir(parents=True, exist_ok=True)
    fig.savefig(maps / f"{name}.png", dpi=100, bbox_inches="tight")
    plt.close(fig)


def off_row(disp: np.ndarray, valid: np.ndarray, gap: float = OFF_ROW) -> np.ndarray:
    """The pixels of a (pseudo) ground truth whose disparity is over `gap` px from the median of the known ones of
    their row: on a drive, what stands off the road and the far field at that height (cars, poles, trees, walls), the
    parts a map that draws the scene's layout gets wrong while its D1 over every pixel, mostly road, looks good."""
    median = np.nanmedian(np.where(valid, disp, np.nan), axis=1, keepdims=True)
    with np.errstate(invalid="ignore"):
        return valid & (np.abs(disp - median) > gap)


def objects_d1(run, indices, truths) -> float:
    """The mean over `indices` of a run's D1 on the off_row pixels of each one's (disparity, valid) ground truth in
    `truths` (the run keeps those frames' maps)."""
    return float(np.nanmean([disparity_metrics(run.disps[i], gt, off_row(gt, valid)).get("d1", np.nan)
                             for i, (gt, valid) in zip(indices, truths)]))


def kitti(path: Path, cfg: Config, *, passes: int, most: int | None, wanted, seeds: int = 1,
          maps: Path | None = None, variants=()) -> list[tuple[list[dict], list[dict]]]:
    """Rows for each KITTI drive under path and seed, and one row per frame, pass and seed; then the same of the
    scored frames (the last pass and the frozen replay) at each of the variants' MAP_FIELDS (remap)."""
    parts = [([], []) for _ in range(1 + len(variants))]          # (rows, frame rows) of the run and each variant
    for name, seq in kitti_sequences(path):
        if not wanted(f"kitti:{name}"):
            continue
        seq = seq.head(most) if most else seq
        n, truth = len(seq), {}

        def load(i: int, seq=seq, n=n, truth=truth):
            k = played(i, n)
            frame = seq[k]
            if k not in truth:                                              # once per frame, not per pass
                truth[k] = sgbm_pseudo_gt(frame, max_disp=KITTI_MAX_DISP)
            return dataclasses.replace(frame, disp=truth[k][0], valid=truth[k][1], focal=None, baseline=None)

        video = FrameSequence(passes * n, load)
        last = played(passes * n - 1, n)
        sgbm_run = run_sgbm(cfg, video.head(n), keep=range(n), desc=f"{name} sgbm")      # loads every frame
        density = 100 * sum(float(valid.mean()) for _, valid in truth.values()) / n
        scored = range((passes - 1) * n, passes * n)                                      # the last pass
        truths = [truth[played(i, n)] for i in scored]                                   # made by SGBM's run
        theirs = objects_d1(sgbm_run, [played(i, n) for i in scored], truths)
        for c in seeded(cfg, seeds):
            osn_run = run_osn(Session.create(c), video, keep=scored, desc=f"{name} osn seed {c.seed}")
            draw(maps, f"{name}_seed{c.seed}", video[passes * n - 1], osn_run.disps[passes * n - 1],
                 sgbm_run.disps[last], "SGBM pseudo ground truth")
            session = osn_run.session         # the net as the last pass left it, played once more, learning no more
            session.cfg = session.cfg.replace(adapt="none")
            frozen = run_osn(session, FrameSequence(n, lambda i, load=load: load(passes * n + i)),
                             keep=range(n) if variants else (), desc=f"{name} osn seed {c.seed}, frozen")
            mine = [osn_run, *remap(osn_run, variants, ((i, load(i)) for i in scored))]
            still = [frozen, *remap(frozen, variants, ((i, load(passes * n + i)) for i in range(n)))]
            for (rows, frame_rows), v, m, s in zip(parts, [{}, *variants], mine, still):
                rows.append({**row(name, "kitti raw", c, passes * n, f"SGBM pseudo, {density:.0f} % of px", m,
                                   sgbm_run, last=n, variant=v),
                             "osn D1 objects %": objects_d1(m, scored, truths), "sgbm D1 objects %": theirs,
                             "osn D1 frozen %": s.mean("d1")})
                frame_rows += [{"scene": name, "seed": c.seed, "pass": r["frame"] // n + 1, "frame": r["name"],
                                "osn loss": r["loss"], **{f"osn {k}": r.get(key) for k, key in METRICS.items()},
                                **{f"sgbm {k}": sgbm_run.rows[played(r["frame"], n)].get(key)
                                   for k, key in METRICS.items()}} for r in m.rows]
    return parts


def seeded(cfg: Config, seeds: int) -> list[Config]:
    """cfg at each of `seeds` random initializations: its seed, seed + 1, ..."""
    return [cfg.replace(seed=cfg.seed + k) for k in range(seeds)]


def per_pass(frame_rows: list[dict]) -> list[dict]:
    """Each scene's passes (per seed): the mean of every metric over the pass's frames, and the spread (sd) of osn's
    D1."""
    rows, keys = [], ("scene", "seed", "pass")
    for scene, seed, number in dict.fromkeys(tuple(r[k] for k in keys) for r in frame_rows):
        group = [r for r in frame_rows if tuple(r[k] for k in keys) == (scene, seed, number)]
        values = {k: np.array([np.nan if r[k] is None else r[k] for r in group], float) for k in group[0]
                  if k not in keys + ("frame",)}
        rows.append({"scene": scene, "seed": seed, "pass": number, "frames": len(group),
                     **{k: float(np.nanmean(v)) for k, v in values.items()},
                     "osn D1 % sd": float(np.nanstd(values["osn D1 %"]))})
    return rows


def repeated(kind: str, pairs, cfg: Config, frames: int, wanted, seeds: int = 1,
             maps: Path | None = None, variants=()) -> list[list[dict]]:
    """§5.4: each pair repeated as a video, osn's last 10 % (per seed) against SGBM on the pair; then the same at each
    of the variants' MAP_FIELDS (remap)."""
    rows, tail = [[] for _ in range(1 + len(variants))], range(frames - len(last(range(frames))), frames)
    for pair in pairs:
        if pair.disp is None or not wanted(f"{kind}:{pair.name}"):
            continue
        scene = scene_config(cfg, pair)
        sgbm_run = run_sgbm(scene, [pair], desc=f"{pair.name} sgbm")
        for c in seeded(scene, seeds):
            osn_run = run_osn(Session.create(c), repeat(pair, frames), keep=tail if variants else (),
                              desc=f"{pair.name} osn seed {c.seed}")
            draw(maps, f"{pair.name}_seed{c.seed}", pair, osn_run.disps[frames - 1], sgbm_run.disps[0],
                 "ground truth")
            runs = [osn_run, *remap(osn_run, variants, ((i, pair) for i in tail))]
            for out, v, r in zip(rows, [{}, *variants], runs):                     # the last 10 %: tail
                out.append(row(pair.name, kind, c, frames, "dense", r, sgbm_run, last=len(tail), variant=v))
    return rows


def versus(rows: list[dict]) -> list[dict]:
    """Per scene, osn against SGBM on the scene's measure (bad-1px; D1 on KITTI's pseudo ground truth): osn's mean
    over the seeds and their spread (sd), SGBM's, the gap (osn - SGBM: negative is osn ahead); then the count of
    scenes where osn is ahead and the mean gap."""
    out = []
    for scene in dict.fromkeys(r["scene"] for r in rows):
        group = [r for r in rows if r["scene"] == scene]
        m = measure(group[0]["kind"])
        mine = np.array([r[f"osn {m}"] for r in group], float)
        theirs = float(group[0][f"sgbm {m}"])
        out.append({"scene": scene, "measure": m, "seeds": len(group), "osn": float(mine.mean()),
                    "osn sd": float(mine.std()), "sgbm": theirs, "gap": float(mine.mean()) - theirs,
                    "osn ahead": bool(mine.mean() < theirs)})
    if out:
        out.append({"scene": "all", "measure": "", "seeds": None, "osn": None, "osn sd": None, "sgbm": None,
                    "gap": float(np.mean([r["gap"] for r in out])),
                    "osn ahead": f"{sum(r['osn ahead'] for r in out)} of {len(out)}"})
    return out


def machine(cfg: Config) -> dict:
    gpu = torch.cuda.get_device_name(0) if cfg.device.startswith("cuda") and torch.cuda.is_available() else None
    return {**report_machine(), "device": cfg.device, "gpu": gpu, "threads": torch.get_num_threads(),
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", type=Path, default=DATA, help="the shared data folder")
    p.add_argument("--preset", default="cpu", help=f"one of {', '.join(PRESETS)}")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="a Config field (repeatable)")
    p.add_argument("--frames", type=int, default=100, help="repeats of each Middlebury and SceneFlow pair")
    p.add_argument("--height", type=int, help="network input height (default: the preset's); width: the preset's "
                   "aspect on KITTI, each pair's own on the others")
    p.add_argument("--seeds", type=int, default=1, help="osn's random initializations per scene (seed, seed + 1, "
                   "...; the first: the preset's or --set seed=K)")
    p.add_argument("--passes", type=int, default=1, help="plays of each KITTI drive (forward, backward, ...)")
    p.add_argument("--kitti-frames", type=int, help="the first N frames of each KITTI drive (default: all)")
    p.add_argument("--scenes", default="", help="comma-separated substrings of kind:name (e.g. tsukuba,kitti); "
                   "default: all")
    p.add_argument("--threads", type=int, help="torch CPU threads (default: torch's)")
    p.add_argument("--json", type=Path, help="write the tables and the run's settings here")
    p.add_argument("--maps", type=Path, help="a figure per scene in this folder (not for publishing: the datasets')")
    p.add_argument("--map", action="append", default=[], metavar="FIELD=VALUE[,...]", help="also the map at these "
                   f"values of the map's fields ({', '.join(MAP_FIELDS)}) from the same learning, scored as a run "
                   "at them would be: one more record per --map (repeatable), with --json beside it as "
                   "<stem>+<FIELD=VALUE,...>.json")
    p.add_argument("--merge", type=Path, nargs="+", metavar="JSON", help="run nothing: one record, with --json, "
                   "from the --json files of runs of one protocol split over processes (by --scenes, or by seed "
                   "with --set seed=K): their rows together, the table against SGBM and the passes made again")
    p.add_argument("--compare", type=Path, nargs=2, metavar=("BASE", "OTHER"), help="run nothing: two --json "
                   "records of one protocol and machine at two configurations, paired by scene and seed")
    args = p.parse_args(argv)
    command = shlex.join(["python", "benchmarks/real_scenes.py", *(sys.argv[1:] if argv is None else argv)])
    if args.compare:
        result = compare(*args.compare, command)
        print(f"{result['title']}\n\n{markdown(result['tables']['paired']['rows'])}\n"
              f"{markdown(result['tables']['per_scene']['rows'])}", end="")
        write(args.json, result)
        return result
    results = [merge(args.merge)] if args.merge else run(args, command)
    paths = [args.json] + [args.json and args.json.with_name(f"{args.json.stem}+{spec}{args.json.suffix}")
                           for spec in args.map]
    for result, path in zip(results, paths):
        show(result)
        write(path, result)
    return results[0]


def show(result: dict) -> None:
    print(f"{result['title']}\n{result['machine']['date']}, torch {result['machine']['torch']}, "
          f"{result['machine']['device']}, {result['machine']['threads']} threads, "
          f"{result['protocol']['seconds']:.0f} s\n")
    print(markdown(result["tables"]["real_scenes"]["rows"], COLUMNS), end="")
    print(f"\nosn against SGBM:\n\n{markdown(result['tables']['versus_sgbm']['rows'])}", end="")
    if passes := result["tables"]["kitti_passes"]["rows"]:
        print(f"\nKITTI, each pass:\n\n{markdown(passes)}", end="")


def write(path: Path | None, result: dict) -> None:
    if path:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(plain(result), indent=2) + "\n")


def run(args, command: str) -> list[dict]:
    """The record of one run: every scene wanted, at the configuration of args; then one per --map, of the same
    learning."""
    if args.threads:
        torch.set_num_threads(args.threads)
    changes = parse_set(args.set)
    cfg = make_config(args.preset, changes, args.height)
    variants = [parse_set(spec.split(","), "--map", MAP_FIELDS) for spec in args.map]
    for spec, v in zip(args.map, variants):
        try:
            cfg.replace(**v)
        except UsageError as e:
            raise BadInput(f"--map {spec}: {e}") from None
    filters = [s.strip().lower() for s in args.scenes.split(",") if s.strip()]
    wanted = lambda name: not filters or any(s in name.lower() for s in filters)  # noqa: E731
    start = time.perf_counter()
    parts = [([], []) for _ in range(1 + len(variants))]          # (rows, frame rows) of the run and each --map
    if (args.data / "kitti_raw").is_dir():
        parts = kitti(args.data / "kitti_raw", cfg, passes=args.passes, most=args.kitti_frames, wanted=wanted,
                      seeds=args.seeds, maps=args.maps, variants=variants)
    for kind, folder, reader in (("middlebury", "middlebury", middlebury), ("sceneflow", "sceneflow", sceneflow)):
        if (args.data / folder).is_dir():
            for (rows, _), more in zip(parts, repeated(kind, reader(args.data / folder), cfg, args.frames, wanted,
                                                       args.seeds, args.maps, variants)):
                rows += more
    protocol = {"data": str(args.data), "frames": args.frames, "seeds": args.seeds, "passes": args.passes,
                "kitti_frames": args.kitti_frames, "height": cfg.height, "scenes": args.scenes,
                "kitti_pseudo_max_disp": KITTI_MAX_DISP, "seconds": time.perf_counter() - start}
    out = []
    for (rows, frame_rows), v in zip(parts, [{}, *variants]):
        config = {"preset": args.preset, "set": {**changes, **v}, "fields": dataclasses.asdict(cfg.replace(**v))}
        seeds = f"{args.seeds} seed(s)" + (f", {noted(v)} made again from the same learning" if v else "")
        out.append(record(title(config, protocol, seeds), command, machine(cfg), config, protocol, rows, frame_rows))
    return out


def title(config: dict, protocol: dict, seeds: str) -> str:
    sets = "".join(f", {k}={v}" for k, v in config["set"].items())
    scenes = f" matching {protocol['scenes']}" if protocol["scenes"] else ""
    return (f"osn ({config['preset']} preset, {protocol['height']} high{sets}) on the real scenes of "
            f"{protocol['data']}{scenes}: {protocol['frames']} repeats per pair, KITTI {protocol['passes']} pass(es), "
            f"{seeds}")


def record(title: str, command: str, where: dict, config: dict, protocol: dict, rows: list[dict],
           frame_rows: list[dict]) -> dict:
    return {"title": title, "command": command, "machine": where, "config": config, "protocol": protocol,
            "tables": {"real_scenes": {"columns": COLUMNS, "rows": rows}, "versus_sgbm": table_record(versus(rows)),
                       "kitti_passes": table_record(per_pass(frame_rows))},
            "kitti_frames": table_record(frame_rows)}


def protocol_of(r: dict) -> dict:
    return {"data": str(DATA), **r["protocol"]}          # files from before the protocol named it: the default


def kept(r: dict) -> dict:
    """What two records' runs must share to be merged (all of it) or compared (all but the configuration)."""
    return {"preset": r["config"]["preset"],
            "configuration": {k: v for k, v in r["config"]["fields"].items() if k != "seed"},
            "protocol": {k: v for k, v in protocol_of(r).items() if k not in ("scenes", "seeds", "seconds")},
            "machine": {k: v for k, v in r["machine"].items() if k != "date"}}


def load(paths: list[Path], flag: str, *, free: tuple[str, ...] = ()) -> list[dict]:
    """The records of paths; one line on a file that is not such a record or differs from the first in more than
    `free` (of kept's keys)."""
    parts, keys = [], []
    for path in paths:
        try:
            parts.append(json.loads(path.read_text()))
            keys.append(kept(parts[-1]))
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
            raise BadInput(f"{flag} {path}: not a --json file of benchmarks/real_scenes.py ({e})") from None
    for path, key in zip(paths[1:], keys[1:]):
        if differ := [k for k, v in key.items() if v != keys[0][k] and k not in free]:
            raise BadInput(f"{flag} {path}: another {' and '.join(differ)} than {paths[0]}")
    return parts


def merge(paths: list[Path]) -> dict:
    """One record from several runs' --json files that differ only in their scenes and seeds (and their dates):
    their rows in the order given, the tables against SGBM and per pass made from all of them. Stops with one line
    on a file that is not such a record, a different protocol, configuration or machine, or a scene and seed twice."""
    parts = load(paths, "--merge")
    rows = [r for part in parts for r in part["tables"]["real_scenes"]["rows"]]
    frame_rows = [r for part in parts for r in part["kitti_frames"]["rows"]]
    if len({(r["scene"], r["seed"]) for r in rows}) < len(rows):
        raise BadInput("--merge: a scene at the same seed is in more than one of the files")
    first, last = parts[0], max(parts, key=lambda r: r["machine"]["date"])
    filters = [part["protocol"]["scenes"] for part in parts]          # "": every scene
    scenes = ",".join(dict.fromkeys(s for f in filters for s in f.split(","))) if all(filters) else ""
    seeds = sorted({r["seed"] for r in rows})
    protocol = {**protocol_of(first), "scenes": scenes, "seeds": len(seeds),
                "seconds": sum(part["protocol"]["seconds"] for part in parts)}
    config = {**first["config"], "set": {k: v for k, v in first["config"]["set"].items() if k != "seed"}}
    return record(title(config, protocol, f"seed(s) {', '.join(map(str, seeds))}, {len(parts)} runs merged"),
                  "; ".join(part["command"] for part in parts), last["machine"], config, protocol, rows,
                  frame_rows)


def sign_test(better: int, worse: int) -> float:
    """Two-sided sign test: the chance of a split at least this uneven between better and worse if neither
    configuration were better (ties left out)."""
    n, k = better + worse, min(better, worse)
    return min(1.0, 2 * sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n) if n else 1.0


def compare(base_path: Path, other_path: Path, command: str) -> dict:
    """OTHER against BASE, paired by scene and seed (the scenes and seeds both have): per pair OTHER - BASE on the
    scene's measure (negative: OTHER better), per scene both's mean over the seeds against SGBM (versus), and an
    "all" row of each: the pairs OTHER is better and worse on, the sign test, the mean and median change; the scenes
    each is ahead of SGBM on, and the mean gap. Stops with one line unless both are records of one protocol on one
    machine."""
    base, other = load([base_path, other_path], "--compare", free=("configuration", "preset"))
    rows = [{(r["scene"], r["seed"]): r for r in part["tables"]["real_scenes"]["rows"]} for part in (base, other)]
    both = [key for key in rows[0] if key in rows[1]]
    if not both:
        raise BadInput(f"--compare {other_path}: no scene at a seed that {base_path} has too")
    paired = []
    for key in both:
        m = measure(rows[0][key]["kind"])
        a, b = rows[0][key][f"osn {m}"], rows[1][key][f"osn {m}"]
        paired.append({"scene": key[0], "seed": key[1], "measure": m, "base": a, "other": b, "change": b - a})
    changes = np.array([r["change"] for r in paired])
    better, worse = int((changes < 0).sum()), int((changes > 0).sum())
    paired.append({"scene": "all", "seed": None, "measure": f"other better on {better} of {len(changes)}, worse on "
                   f"{worse}; sign test p = {sign_test(better, worse):.2g}", "base": None, "other": None,
                   "change": f"mean {changes.mean():+.3g}, median {np.median(changes):+.3g}"})
    sides = [versus([rows[i][key] for key in both]) for i in (0, 1)]
    per_scene = [{"scene": a["scene"], "measure": a["measure"], "seeds": a["seeds"], "base": a["osn"],
                  "other": b["osn"], "sgbm": a["sgbm"], "base gap": a["gap"], "other gap": b["gap"],
                  "base ahead": a["osn ahead"], "other ahead": b["osn ahead"]} for a, b in zip(*sides)]
    fields, others = (kept(part)["configuration"] for part in (base, other))   # the fields but the seed
    differ = {k: [fields.get(k), others.get(k)] for k in fields | others if fields.get(k) != others.get(k)}
    named = ", ".join(f"{k} {x} -> {y}" for k, (x, y) in differ.items()) or "the same configuration"
    return {"title": f"{other_path} against {base_path} ({named}): {len(both)} pairs of scene and seed",
            "command": command, "machine": base["machine"], "protocol": protocol_of(base),
            "config": {"base": base["config"], "other": other["config"], "differ": differ},
            "tables": {"paired": table_record(paired), "per_scene": table_record(per_scene)}}


if __name__ == "__main__":
    try:
        main()
    except BadInput as e:
        print(f"real_scenes.py: error: {e}", file=sys.stderr)
        sys.exit(2)
