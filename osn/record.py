"""A run's record: one row per frame, the CSV streamed as each is made, the progress bar, the means and "the last
10 %" (the frames a summary scores), summary.json; and a notebook's: its tables (CSV, Markdown) and metrics.json,
which the report is built from, and its figures. The CLI, the notebooks and the benchmarks record through this
module; nothing else writes those.
"""
from __future__ import annotations

import csv
import json
import math
from collections import deque
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .errors import UsageError
from .metrics import finite_mean

TAIL = 0.1                   # "the last 10 %": the fraction of a run's frames that its second summary covers
TEXT = ("name", "condition", "status")   # the columns that are not numbers


def frame_row(r, *, loss: bool = True, **extra) -> dict:
    """One frame's row from an osn.online.FrameResult: frame, name, the `extra` columns (condition, photo, ...), the
    loss and its parts (loss_data, loss_reg, ...; none where loss is False: SGBM learns nothing), status, seconds and
    the metrics the frame's ground truth allows."""
    losses = {"loss": r.loss, **{f"loss_{k}": v for k, v in r.parts.items()}} if loss else {}
    return {"frame": r.index, "name": r.name, **extra, **losses, "status": r.status, "seconds": r.seconds,
            **r.metrics}


def values(rows: list[dict], key: str) -> np.ndarray:
    """One column as floats, nan where a row lacks it."""
    return np.array([row.get(key, math.nan) for row in rows], dtype=float)


def last(rows: list, fraction: float = TAIL) -> list:
    """The last `fraction` of the rows (at least one, none of none)."""
    return rows[-max(1, math.ceil(fraction * len(rows))):] if rows else []


def first(rows: list, fraction: float = TAIL) -> list:
    """The first `fraction` of the rows, as many as last() gives."""
    return rows[:len(last(rows, fraction))]


def means(rows: list[dict], keys=None, *, skip=("frame", "seconds")) -> dict[str, float]:
    """The mean of the finite values of each numeric column (keys, default: every one not in skip); nan where a
    column has none."""
    if keys is None:
        keys = dict.fromkeys(k for row in rows for k, v in row.items() if k not in skip
                             and isinstance(v, (int, float)) and not isinstance(v, bool))
    return {k: finite_mean([v if isinstance(v := row.get(k), (int, float)) else np.nan for row in rows])
            for k in keys}


def summary(rows: list[dict]) -> dict:
    """summary.json's part that the rows give: the frame count, the means of every numeric column but the frame
    index over the whole run and over its last 10 % (None where a column has no finite value: JSON)."""
    def plain(m):
        return {k: v if math.isfinite(v) else None for k, v in m.items()}
    return {"frames": len(rows), "mean": plain(means(rows, skip=("frame",))),
            "mean_last_10pct": plain(means(last(rows), skip=("frame",)))}


def write_summary(path: Path, rows: list[dict], about: dict) -> None:
    """summary.json: summary(rows) and `about` (the method, config, versions, device, date: the caller's)."""
    Path(path).write_text(json.dumps({**summary(rows), **about}, indent=2) + "\n")


def read_csv(path: Path) -> list[dict]:
    """A metrics.csv's rows, the numbers as floats (nan where empty)."""
    with open(path, newline="") as f:
        return [{k: v if k in TEXT else float(v or "nan") for k, v in row.items()} for row in csv.DictReader(f)]


class Recorder:
    """The rows of one run as its frames come: kept in `rows`, written to `path` (a CSV, flushed after every row, so
    a killed run keeps every frame it finished) and shown on a progress bar (frames per second and the running
    loss). `keep`: for a resumed run, how many rows of the CSV already at `path` stay (the earlier run's, up to its
    checkpoint); the rest of that file is cut. Use as a context manager, or call close()."""

    def __init__(self, path=None, *, total: int | None = None, keep: int | None = None, desc: str | None = None,
                 quiet: bool = False, mininterval: float = 0.1):
        self.rows, self.path, self.file, self.writer = [], path and Path(path), None, None
        self.recent = deque(maxlen=10)
        done = 0
        if self.path is not None:
            self.file, self.writer = self._open(keep)
            done = keep or 0
        self.bar = tqdm(total=total and done + total, initial=done, desc=desc, unit="frame", disable=quiet,
                        dynamic_ncols=True, mininterval=mininterval)

    def _open(self, keep):
        if keep is None:
            return open(self.path, "w", newline=""), None
        header, *rows = _table(self.path) or [[]]
        if len(rows) < keep:
            raise UsageError(f"{self.path}: {len(rows)} rows, but the checkpoint is at frame {keep}")
        if len(rows) > keep:
            with open(self.path, "w", newline="") as f:
                csv.writer(f).writerows([header, *rows[:keep]])
        f = open(self.path, "a", newline="")
        return f, csv.DictWriter(f, fieldnames=header, restval="", extrasaction="ignore") if header else None

    def add(self, row: dict) -> None:
        self.rows.append(row)
        if self.file is not None:
            if self.writer is None:     # the first row names the columns
                self.writer = csv.DictWriter(self.file, fieldnames=list(row), restval="", extrasaction="ignore")
                self.writer.writeheader()
            self.writer.writerow(row)
            self.file.flush()
        self.recent.append(row)
        losses = [v for r in self.recent if math.isfinite(v := r.get("loss", math.nan))]
        self.bar.update()
        self.bar.set_postfix(fps=f"{1 / max(row['seconds'], 1e-9):.2f}",
                             **({"loss": f"{np.mean(losses):.4f}"} if losses else {}), refresh=False)

    def close(self) -> None:
        self.bar.close()
        if self.file is not None:
            self.file.close()

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _table(path: Path) -> list[list[str]]:
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.reader(f))


# --- what a notebook writes: tables (CSV, Markdown), metrics.json (what the report reads), figures ---

def out_folder(out_dir, *, fresh: bool = False) -> Path:
    """out_dir, made if need be; fresh: a notebook's start, which drops the metrics.json of an earlier run there."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if fresh:
        (out / "metrics.json").unlink(missing_ok=True)
    return out


def markdown(rows: list[dict], columns=None) -> str:
    """A Markdown table; numbers to 4 significant digits, missing or non-finite values empty."""
    columns = list(columns or dict.fromkeys(k for row in rows for k in row))

    def cell(v):
        if isinstance(v, float):
            return f"{v:.4g}" if math.isfinite(v) else ""
        return "" if v is None else str(v)

    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(cell(row.get(c)) for c in columns) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def write_csv(rows: list[dict], out_dir, name: str, columns=None) -> Path:
    """rows as out_dir/name.csv (per-frame rows: too long for the report); returns out_dir."""
    columns = list(columns or dict.fromkeys(k for row in rows for k in row))
    out = out_folder(out_dir)
    with open(out / f"{name}.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns, restval="", extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    return out


def write_table(rows: list[dict], out_dir, name: str, columns=None) -> str:
    """rows as out_dir/name.csv and out_dir/name.md, and under "tables" in out_dir/metrics.json (name ->
    {"columns": [...], "rows": [{column: value}]}: what the report is built from); returns the Markdown."""
    columns = list(columns or dict.fromkeys(k for row in rows for k in row))
    out = write_csv(rows, out_dir, name, columns)
    text = markdown(rows, columns)
    (out / f"{name}.md").write_text(text)
    metrics = read_metrics(out)
    metrics.setdefault("tables", {})[name] = table_record(rows, columns)
    _dump(metrics, out)
    return text


def table_record(rows: list[dict], columns=None) -> dict:
    """A table as the report reads it (metrics.json's "tables", a speed file's): every column of every row; the
    columns by default the first row's."""
    columns = list(rows[0] if rows else []) if columns is None else list(columns)
    return {"columns": columns, "rows": [{c: row.get(c) for c in columns} for row in rows]}


def plain(value):
    """JSON-ready: numpy scalars to Python, non-finite floats to None, paths to strings, keys to strings."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, (np.generic,)):
        value = value.item()
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Path):
        return str(value)
    return value


def read_metrics(out_dir) -> dict:
    """out_dir/metrics.json, or {} before anything was written."""
    path = Path(out_dir) / "metrics.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def _dump(metrics: dict, out: Path) -> None:
    (out / "metrics.json").write_text(json.dumps(plain(metrics), indent=2) + "\n")


def write_metrics(metrics: dict, out_dir) -> None:
    """metrics into out_dir/metrics.json (non-finite values as null), beside the tables write_table put there."""
    out = out_folder(out_dir)
    _dump({**read_metrics(out), **metrics}, out)


def save_figure(fig, out_dir, name: str) -> None:
    """fig as out_dir/name (PNG), under the fixed name the tests and the README expect."""
    fig.savefig(out_folder(out_dir) / name, dpi=110, bbox_inches="tight")
