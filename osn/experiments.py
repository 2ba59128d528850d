"""What the notebooks (one per experiment of §5) share: their protocols. A config from a preset and the notebook's
parameters, the data each reads (or the command that fetches it), osn and SGBM run over the same frames into one row
per frame (osn.record), priming, the repeated pair, the KITTI split, means per condition, the four ablation types and
the additions' steps. What a notebook writes (tables, metrics.json, figures) is osn.record's.

Stopping for the user (a bad parameter, no GPU, missing data) raises osn.errors' one-line exceptions, which a notebook
shows as that line.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from . import baselines, record
from .checkpoint import checkpoint_config, load_checkpoint, save_checkpoint
from .config import ADDITIONS, LABELS, METHODS, PRESETS, Config, method_of
from .data import FrameSequence, driving, kitti_odometry, kitti_raw, middlebury, motorcycle, repeat
from .errors import MissingData, UsageError
from .metrics import finite_mean
from .online import Session, run_online
from .record import means  # the notebooks' ex.means
from .warp import warp

# §5.3: the four variants of the ablation, (lstm, backprop)
TYPES = {1: (False, False), 2: (False, True), 3: (True, False), 4: (True, True)}

# how to get each kind of data (data_scripts/<dataset>.py), or a checkpoint (the prime notebook)
FETCH = {
    "kitti": "python data_scripts/kitti_raw.py --root {root} --drives sample",
    "synthia": "python data_scripts/synthia.py --root {root} --sequences 01 --conditions spring dawn night",
    "middlebury": "python data_scripts/middlebury.py --root {root} --years 2005 2006",
    "sceneflow": "python data_scripts/sceneflow.py --root {root} --dataset monkaa",
    "checkpoint": "papermill notebooks/prime.ipynb out/prime.ipynb -p out_dir out/prime  (writes out/prime/prime.pt)",
}


# --- configuration -------------------------------------------------------------------------------------------------

# the input size of the CPU protocol of a study that does not fit the CPU budget (30 minutes on this project's 2-core
# CPU) at the cpu preset's 128x256: the ablation (three seeds), the KITTI VO table and the season video
SMALL = (96, 192)


def config(preset: str = "cpu", *, height=None, width=None, max_disp=None, seed=None, device=None,
           small: bool = False) -> Config:
    """PRESETS[preset] with the notebook parameters that are set (None or "" keep the preset's value); small: the
    cpu preset at SMALL instead of 128x256. Stops with one line when the device is a GPU that torch does not see, or
    the size is one the network cannot take."""
    if preset not in PRESETS:
        raise UsageError(f"preset {preset!r}: not one of {', '.join(PRESETS)}")
    if small and preset == "cpu":
        height, width = height or SMALL[0], width or SMALL[1]
    given = dict(height=height, width=width, max_disp=max_disp, seed=seed, device=device)
    cfg = PRESETS[preset].replace(**{k: v for k, v in given.items() if v not in (None, "")})
    return cfg.runnable(f" (preset {preset!r})")


def methods(spec: str) -> list[str]:
    """The `methods` parameter, "paper,osn,sgbm" or any subset, as a list in that order: osn's two methods
    (osn.config.METHODS) and the StereoSGBM baseline. Stops with one line on an unknown name."""
    names = [m.strip() for m in spec.split(",") if m.strip()]
    unknown = [m for m in names if m not in LABELS]
    if unknown or not names:
        raise UsageError(f"methods {spec!r}: a comma-separated subset of {','.join(LABELS)}")
    return [m for m in LABELS if m in names]


def learners(spec: str) -> list[str]:
    """The osn methods among `methods(spec)` (those that learn; not sgbm)."""
    return [m for m in methods(spec) if m in METHODS]


def method_config(cfg: Config, method: str) -> Config:
    """cfg run as `method` (osn.config.METHODS): its size, device and seed, the method's fields."""
    return cfg.replace(**METHODS[method])


def label(method: str) -> str:
    return LABELS[method]


def scene_config(cfg: Config, frame, *, fit_width: bool = True, max_disp=None) -> Config:
    """cfg for one Middlebury scene: its width set to keep the frame's aspect ratio at cfg.height (a multiple of
    4 * scale) if fit_width, and its disparity range max_disp, else the scene's own: its ground truth's largest
    value rounded up to 16 px (Middlebury publishes each scene's range, ndisp; a quarter of the width, the
    generic default, is several times a scene's own and costs SGBM much of its accuracy)."""
    h, w = frame.left.shape[:2]
    if fit_width:
        cfg = cfg.replace(width=cfg.replace(width=cfg.height * w / h).nearest_size()[1])
    if not max_disp and frame.disp is not None and frame.valid.any():
        max_disp = int(math.ceil(float(np.nanmax(frame.disp[frame.valid])) / 16) * 16)
    return cfg.replace(max_disp=max_disp or cfg.max_disp)


def require(path, kind: str) -> Path:
    """path if it exists; else stop with one line naming the command that fetches (or makes) it."""
    path = Path(path).expanduser()
    if not path.exists():
        raise MissingData(f"{path}: not found; get it with: {FETCH[kind].format(root=path)}")
    return path


def session(cfg: Config, checkpoint: str = "", method: str = "osn", **changes) -> Session:
    """Random weights from cfg run as `method` (§5: no pre-training), or a checkpoint's weights, optimizer and cLSTM
    states run at cfg's size, disparity range and device; `{method}` in the checkpoint's path is replaced by the
    method's name (the prime notebook writes prime_paper.pt and prime_osn.pt); changes: other fields that leave
    the architecture alone (adapt)."""
    if not checkpoint:
        return Session.create(method_config(cfg, method).replace(**changes))
    path = require(checkpoint.format(method=method), "checkpoint")
    session = load_checkpoint(path, height=cfg.height, width=cfg.width, max_disp=cfg.max_disp, device=cfg.device,
                              **changes)
    if (found := method_of(session.cfg)) != method:
        raise UsageError(f"{path}: a checkpoint of {found or 'a mix of the methods'}, not of {method}; "
                         "put {method} in the checkpoint path to give one per method")
    return session


# --- running -------------------------------------------------------------------------------------------------------

@dataclass
class Run:
    """One method over one video: a row per frame (frame, name, condition, loss, status, seconds, photo, and the
    metrics the frame's ground truth allows), the left disparities of the frames kept (the last one always) and,
    for osn, the net's raw outputs of the frames kept (FrameResult.raw: the map at other MAP_FIELDS)."""
    method: str
    rows: list[dict]
    disps: dict[int, np.ndarray] = field(repr=False)
    session: Session | None = field(default=None, repr=False)
    raws: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict, repr=False)

    def values(self, key: str) -> np.ndarray:
        return record.values(self.rows, key)

    def mean(self, key: str, start: int = 0, stop: int | None = None) -> float:
        return finite_mean(self.values(key)[start:stop])

    def tail(self, key: str, fraction: float = record.TAIL) -> float:
        """Mean over the last `fraction` of the frames (at least one)."""
        return finite_mean(record.values(record.last(self.rows, fraction), key))

    def has(self, key: str) -> bool:
        return bool(np.isfinite(self.values(key)).any())


def run_osn(session: Session, frames, *, keep=(), desc: str = "osn") -> Run:
    """osn.run_online over frames, with a progress bar; the run's method is the session's (paper or osn)."""
    return _collect(method_of(session.cfg) or "osn", lambda tapped: run_online(session, tapped), frames, keep, desc,
                    session)


def run_method(method: str, cfg: Config, frames, *, checkpoint: str = "", keep=(), desc: str = "", **changes) -> Run:
    """One of methods() over frames: osn as `method` (from random weights or the method's checkpoint), or SGBM."""
    desc = desc or method
    if method == "sgbm":
        return run_sgbm(cfg, frames, keep=keep, desc=desc)
    return run_osn(session(cfg, checkpoint, method, **changes), frames, keep=keep, desc=desc)


def run_sgbm(cfg: Config, frames, *, keep=(), desc: str = "sgbm") -> Run:
    """OpenCV SGBM (osn.baselines.run_sgbm) over the same frames, scored the same way."""
    return _collect("sgbm", lambda tapped: baselines.run_sgbm(cfg, tapped), frames, keep, desc)


def _collect(method, start, frames, keep, desc, session=None) -> Run:
    total = len(frames) if hasattr(frames, "__len__") else None
    keep = {k % total if total and k < 0 else k for k in keep}
    seen = {}

    def tapped():                  # the frame of each result, for its condition and the photometric error
        for f in frames:
            seen["frame"] = f
            yield f

    disps, raws, last = {}, {}, None
    with record.Recorder(total=total, desc=desc, mininterval=2) as recorder:
        for r in start(tapped()):
            frame = seen["frame"]
            recorder.add(record.frame_row(r, condition=frame.condition, photo=photometric_error(frame, r.disp),
                                          loss=session is not None))
            if r.index in keep:
                disps[r.index] = r.disp
                if r.raw is not None:
                    raws[r.index] = r.raw
            last = r
    if last is not None:
        disps[last.index] = last.disp
    return Run(method, recorder.rows, disps, session, raws)


def reconstruct_left(frame, disp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The left view rebuilt from the right one with the left disparity (osn.loss.warp), (H, W, 3), and the mask of
    pixels whose source lies inside the right image."""
    right = torch.from_numpy(np.ascontiguousarray(frame.right, np.float32)).permute(2, 0, 1)[None]
    d = torch.from_numpy(np.ascontiguousarray(disp, np.float32))[None, None]
    warped, inside = warp(right, d, sign=-1)
    return warped[0].permute(1, 2, 0).numpy(), inside[0, 0].numpy() > 0


def photometric_error(frame, disp: np.ndarray) -> float:
    """Mean |I_L - I_L'| (intensities in [0, 1], mean over the colours) where the warp stays inside the image:
    the reconstruction error that needs no ground truth."""
    recon, inside = reconstruct_left(frame, disp)
    return finite_mean(np.abs(recon - frame.left).mean(axis=2)[inside])


def prime(cfg: Config, frames, *, method: str = "osn", checkpoint: str = "", desc: str = "") -> Run:
    """§5.1's network prime: learn online on frames from random weights (or from a checkpoint) as `method`;
    run.session is the primed session, for osn.save_checkpoint."""
    return run_osn(session(cfg, checkpoint, method), frames, desc=desc or f"prime {method}")


def prime_methods(spec: str, cfg: Config, frames, out_dir, checkpoint: str = "") -> tuple[str, dict[str, Run]]:
    """Each osn method of `spec` primed on frames and saved as out_dir/prime_<method>.pt, unless `checkpoint`
    (with {method} in it) is given. Returns the checkpoint path pattern and the priming runs."""
    if checkpoint:
        return checkpoint, {}
    runs = {m: prime(cfg, frames, method=m) for m in learners(spec)}
    pattern = str(Path(out_dir) / "prime_{method}.pt")
    for m, run in runs.items():
        save_checkpoint(run.session, pattern.format(method=m))
    return pattern, runs


def repeated_pair(cfg: Config, pair, frames: int, *, method: str = "osn", checkpoint: str = "") -> Run:
    """§5.4's protocol: osn as `method` on the pair repeated as a `frames`-frame video, or SGBM on the pair once
    (it does not learn, so the repeats would give the same map)."""
    if method == "sgbm":
        return run_sgbm(cfg, [pair], desc=f"{pair.name} sgbm")
    return run_method(method, cfg, repeat(pair, frames), checkpoint=checkpoint, desc=f"{pair.name} {method}")


def pooled(runs, keys=None) -> dict[str, float]:
    """Means over the frames of several runs together (every frame counts once, as over one long video)."""
    return means([row for run in runs for row in run.rows], keys)


# --- data ----------------------------------------------------------------------------------------------------------

def video(data: str, cfg: Config, frames: int | None, *, seed: int = 0, sparse: bool = False):
    """(name, frames) of a driving video: data "" the built-in street (osn.data.driving, at cfg's size, seed), else
    the first KITTI drive or sequence found under data."""
    if not data:
        return f"driving (built-in, seed {seed})", driving(frames=frames, height=cfg.height, width=cfg.width,
                                                          max_disp=cfg.max_disp, seed=seed, sparse=sparse)
    name, seq = kitti_sequences(data)[0]
    return name, seq if frames is None else seq.head(frames)


def middlebury_scenes(data: str) -> list:
    """The built-in Motorcycle pair (data ""), or every Middlebury scene with ground truth under data."""
    if not data:
        return [motorcycle()]
    scenes = list(middlebury(require(data, "middlebury")))
    for s in scenes:
        if s.disp is None:
            print(f"{s.name}: no ground truth, left out")
    return [s for s in scenes if s.disp is not None]


def protocol(data: str, cfg: Config, frames: int, *, seed: int = 0, primed: bool = False, tests: int = 5):
    """§5.1's protocol: a priming video (None when primed already) and `tests` unseen test videos, [(name, frames)].
    Built in: priming on the street of `seed`, tests on the streets of seed + 1, seed + 2, ... with sparse
    (LIDAR-like) ground truth. With data: KITTI sequences split by kitti_split."""
    if data:
        return kitti_split(kitti_sequences(data), frames, primed=primed, most=tests)
    primer = None if primed else video("", cfg, frames, seed=seed)[1]
    return primer, [video("", cfg, frames, seed=seed + k, sparse=True) for k in range(1, tests + 1)]


def kitti_sequences(path) -> list[tuple[str, FrameSequence]]:
    """Every KITTI raw drive (image_02/) and odometry sequence (image_2/ with calib.txt) at or up to three levels
    below path, in path order: a drive, a date folder, a sequence, sequences/ or the folder holding dataset/."""
    root = require(path, "kitti")
    found = []
    for pattern in ("", "*", "*/*", "*/*/*"):
        for p in sorted(root.glob(pattern)) if pattern else [root]:
            if (p / "image_02").is_dir() and (p.parent / "calib_cam_to_cam.txt").is_file():
                found.append((p.name, kitti_raw(p)))
            elif (p / "image_2").is_dir() and (p / "calib.txt").is_file():
                found.append((p.name, kitti_odometry(p)))
        if found:
            return found
    raise MissingData(f"{root}: no KITTI raw drive or odometry sequence; get one with: "
                     f"{FETCH['kitti'].format(root=root)}")


def kitti_split(sequences, frames: int | None, *, primed: bool, most: int = 5):
    """§5.1's protocol on real sequences: prime on the first `frames` frames of the first sequence, then test on up
    to `most` other sequences (their first `frames` frames each). With one sequence, test on the `frames` frames
    after the priming ones; with a primed checkpoint, no priming and every sequence is a test.
    Returns (priming frames or None, [(name, test frames)])."""
    def part(seq, start=0):
        stop = len(seq) if frames is None else min(len(seq), start + frames)
        return FrameSequence(stop - start, lambda i: seq[start + i])

    if primed:
        return None, [(name, part(seq)) for name, seq in sequences[:most]]
    (name, first), rest = sequences[0], sequences[1:most + 1]
    if rest:
        return part(first), [(n, part(s)) for n, s in rest]
    n = frames if frames is not None else len(first) // 2
    return part(first), [(f"{name} (frames {n}-)", part(first, n))]


# --- summaries -----------------------------------------------------------------------------------------------------

def spread(n: int, k: int) -> list[int]:
    """Up to k frame indices spread evenly over the second half of an n-frame video, the last one included."""
    return sorted({int(round(i)) for i in np.linspace(n // 2, n - 1, k)}) if n > 1 else [0]


def condition_starts(rows: list[dict]) -> list[int]:
    """Row indices where the condition changes (the first row's not counted)."""
    return [i for i in range(1, len(rows)) if rows[i]["condition"] != rows[i - 1]["condition"]]


def per_condition(rows: list[dict], key: str = "epe", first: int | None = None) -> dict[str, float]:
    """Mean of key over the first `first` frames of each condition (all its frames if None), in video order."""
    groups: dict[str, list] = {}
    for row in rows:
        groups.setdefault(row["condition"], []).append(row.get(key, math.nan))
    return {c: finite_mean(v[:first]) for c, v in groups.items()}


def change_response(rows: list[dict], key: str = "epe", window: int | None = None) -> list[dict]:
    """At each condition change: the mean of key over the `window` frames before it, the `window` after it, and the
    last `window` of the new condition (default window: a twentieth of a condition, at least 3 frames). Adapting
    means after > before (the change hurts) and end < after (the network recovers)."""
    starts = condition_starts(rows)
    bounds = [0, *starts, len(rows)]
    if window is None:
        window = max(3, min(b - a for a, b in zip(bounds, bounds[1:])) // 20)
    values = np.array([row.get(key, math.nan) for row in rows], dtype=float)
    out = []
    for start, stop in zip(starts, bounds[2:]):
        out.append({"frame": start, "condition": rows[start]["condition"], "window": window,
                    "before": finite_mean(values[max(0, start - window):start]),
                    "after": finite_mean(values[start:start + window]),
                    "end": finite_mean(values[max(start, stop - window):stop])})
    return out


# --- the ablation (§5.3) -------------------------------------------------------------------------------------------

def ablation_checkpoints(checkpoint: str, spec: str, cfg: Config, frames, out_dir):
    """A primed LSTM net and a primed no-LSTM net of each osn method of `spec`, for the four types: the checkpoints
    named in `checkpoint` (comma-separated; each one's config says which method and net it is), and the missing ones
    primed here on `frames` from random weights and saved in out_dir as prime_<method>_lstm.pt / _nolstm.pt.
    Returns {(method, lstm): path}, {(method, lstm): prime run}."""
    paths, runs = {}, {}
    for name in (c.strip() for c in checkpoint.split(",") if c.strip()):
        path = require(name, "checkpoint")
        saved = checkpoint_config(path)
        key = (method_of(saved), saved.lstm)
        if key in paths:
            raise UsageError(f"checkpoint: {paths[key]} and {path} are both {net_name(*key)} nets")
        paths[key] = path
    for method in learners(spec):
        for lstm in (True, False):
            if (method, lstm) not in paths:
                key = (method, lstm)
                runs[key] = prime(cfg.replace(lstm=lstm), frames, method=method, desc=f"prime {net_name(*key)}")
                paths[key] = Path(out_dir) / f"prime_{method}_{'lstm' if lstm else 'nolstm'}.pt"
                save_checkpoint(runs[key].session, paths[key])
    return paths, runs


def net_name(method: str | None, lstm: bool) -> str:
    return f"{method or 'mixed'} {'LSTM' if lstm else 'no-LSTM'}"


def run_type(kind: int, method: str, checkpoints: dict, cfg: Config, frames, *, keep=()) -> Run:
    """Ablation type 1-4 (TYPES) of `method` on frames, from the primed checkpoint of its architecture; types 1
    and 3 never update the weights, types 2 and 4 keep learning."""
    lstm, backprop = TYPES[kind]
    return run_osn(session(cfg, str(checkpoints[method, lstm]), method, adapt="full" if backprop else "none"),
                   frames, keep=keep, desc=f"{method} type {kind}")


# §5.3's four comparisons: (what is switched on, the type with it, the type without it)
EFFECTS = [("LSTM", 3, 1), ("LSTM", 4, 2), ("backprop", 2, 1), ("backprop", 4, 3)]


def seed_means(seeds: list[dict]) -> dict:
    """The mean over seeds of nested {name: ... {key: value}} dicts of the same shape, one per seed."""
    first = seeds[0]
    if isinstance(first, dict):
        return {k: seed_means([s[k] for s in seeds]) for k in first}
    return float(np.mean(seeds))


def seed_sd(values) -> float:
    """The spread (sd, n - 1) of a value over seeds; nan for one seed."""
    return float(np.std(values, ddof=1)) if len(values) > 1 else math.nan


def ablation_effects(seeds: list[dict[int, dict[str, float]]], key: str) -> list[dict]:
    """Each of EFFECTS on the mean `key` (an error: lower is better) of each type, over one or more seeds (a list
    of {type: means}, one per seed): both errors and their change (means over the seeds), and the relative gain
    (e_without - e_with) / e_without of each seed, positive where the switch helps: its mean, its sd over the seeds
    (nan for one seed) and the number of seeds where it helps."""
    mean, rows = seed_means(seeds), []
    for effect, on, off in EFFECTS:
        gains = np.array([(s[off][key] - s[on][key]) / s[off][key] if s[off][key] else math.nan for s in seeds])
        rows.append({"effect": effect, "types": f"{on} against {off}", "with": mean[on][key],
                     "without": mean[off][key], "change": mean[on][key] - mean[off][key], "gain": float(gains.mean()),
                     "gain sd": seed_sd(gains),
                     "helps in": f"{int((gains > 0).sum())} of {len(seeds)} seeds"})
    return rows


# --- what each addition buys (the additions notebook) ------------------------------------------------------------

def addition_steps(kinds: str = "cumulative,alone") -> dict[str, dict]:
    """Configurations from the paper's method towards osn's (osn.config.ADDITIONS), as {name: fields to set}:
    "paper" itself, then "cumulative": each addition on top of the ones before it (the last is osn's defaults),
    and "alone": each addition on the paper's method by itself (the first is the first cumulative one, not
    repeated)."""
    kinds = {k.strip() for k in kinds.split(",") if k.strip()}
    if not kinds <= {"cumulative", "alone"}:
        raise UsageError(f"steps {','.join(sorted(kinds))}: cumulative, alone or both")
    osn, names = METHODS["osn"], list(ADDITIONS)
    steps = {"paper": {}}
    for i, name in enumerate(names):
        if "cumulative" in kinds:
            steps[f"+ {name}" if i == 0 else f"... + {name}"] = {f: osn[f] for n in names[:i + 1]
                                                                  for f in ADDITIONS[n][0]}
        if "alone" in kinds and (i > 0 or "cumulative" not in kinds):
            steps[f"{name} alone"] = {f: osn[f] for f in ADDITIONS[name][0]}
    return steps


def addition_verdicts(bad1: dict[str, dict[str, float]], steps: dict[str, dict]) -> list[dict]:
    """For each addition, alone (against the paper's method) and as its cumulative step (against the step before):
    on how many scenes it lowers bad-1px, counted over the scenes it was not chosen on (ADDITIONS), and the rule's
    verdict: on by default only if it helps on most of those. bad1: {step: {scene: bad-1px}}."""
    names, rows = list(ADDITIONS), []

    def step_of(name: str, kind: str) -> str | None:
        found = [s for s in steps if (s.endswith(f"+ {name}") if kind == "cumulative" else s == f"{name} alone")]
        if not found and kind == "alone" and name == names[0]:   # the first addition alone is its cumulative step
            return step_of(name, "cumulative")
        return found[0] if found else None

    for i, name in enumerate(names):
        chosen_on = set(ADDITIONS[name][1])
        before = "paper" if i == 0 else step_of(names[i - 1], "cumulative")
        for kind, (step, base) in {"cumulative": (step_of(name, "cumulative"), before),
                                   "alone": (step_of(name, "alone"), "paper")}.items():
            if step not in bad1 or base not in bad1:
                continue
            held_out = [sc for sc in bad1[step] if sc not in chosen_on and math.isfinite(bad1[step][sc])
                        and math.isfinite(bad1[base].get(sc, math.nan))]
            helps = [sc for sc in held_out if bad1[step][sc] < bad1[base][sc]]
            rows.append({"addition": name, "as": kind, "against": base, "chosen on": ", ".join(sorted(chosen_on)),
                         "held-out scenes": len(held_out), "helps on": len(helps),
                         "verdict": "keep" if len(helps) * 2 > len(held_out) else "opt-in"})
    return rows
