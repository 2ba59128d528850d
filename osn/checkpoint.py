"""A session on disk: save, load and read a checkpoint (weights, optimizer, config, cLSTM states, the guard's
memory), with the architecture check. The one place that unpickles one."""
from __future__ import annotations

import dataclasses
import os
import tempfile
from pathlib import Path

import torch

from .config import Config
from .errors import DataError, UsageError
from .online import Session, guarded_tensors, lstm_cells

KEYS = {"config", "model", "optimizer", "lstm", "frames_seen"}


def save_checkpoint(session: Session, path: str | Path) -> None:
    """Weights, optimizer, config, cLSTM states, frame count and the guard's memory (failures, the
    last good weights): enough to continue exactly where it stopped. Written to a temporary file first and then
    renamed over `path`, so that a kill during the write leaves the previous checkpoint whole."""
    path = Path(path)
    good = None if session.good is None else [t.detach().cpu() for t in session.good[1]]
    state = {"config": dataclasses.asdict(session.cfg), "model": session.model.state_dict(),
             "optimizer": session.optimizer.state_dict(), "lstm": [c.state for c in lstm_cells(session.model)],
             "frames_seen": session.frames_seen, "updates": session.updates,
             "failures": session.failures, "mad": session.mad, "good": good}
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(state, f)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def read_checkpoint(path: str | Path) -> tuple[dict, Config]:
    """The checkpoint's contents (on the CPU) and its config; DataError, naming the file, for anything that is not
    an osn checkpoint of this version."""
    if not Path(path).is_file():
        raise DataError(f"{path}: no such checkpoint file")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
        missing = KEYS - set(ckpt)
    except Exception as e:  # any failure to unpickle means the same thing to the user
        raise DataError(f"{path}: not an osn checkpoint ({type(e).__name__})") from None
    if missing:
        raise DataError(f"{path}: not an osn checkpoint (lacks {', '.join(sorted(missing))})")
    try:
        return ckpt, Config(**ckpt["config"])
    except TypeError as e:
        raise DataError(f"{path}: not an osn checkpoint of this version ({e})") from None


def checkpoint_config(path: str | Path) -> Config:
    return read_checkpoint(path)[1]


def load_checkpoint(path: str | Path, **overrides) -> Session:
    """A primed session; `overrides` change config fields that do not alter the architecture (lr, adapt, size,
    device, ...)."""
    ckpt, saved = read_checkpoint(path)
    if changed := saved.architecture_changes(overrides):
        name = changed[0]
        raise UsageError(f"{path}: {name}={overrides[name]} would change the checkpoint's architecture "
                         f"({name}={getattr(saved, name)}); leave {name} at the checkpoint's")
    session = Session.create(saved.replace(**overrides))
    session.model.load_state_dict(ckpt["model"])
    session.optimizer.load_state_dict(ckpt["optimizer"])
    dev = session.cfg.device
    for cell, state in zip(lstm_cells(session.model), ckpt["lstm"]):
        cell.state = None if state is None else tuple(s.to(dev) for s in state)
    session.frames_seen = ckpt["frames_seen"]
    session.updates, session.mad = ckpt["updates"], ckpt["mad"]
    session.failures = ckpt.get("failures", 0)          # checkpoints before the guard's state was saved: a fresh guard
    good = ckpt.get("good") or []           # the guard's copies; where they are not of these tensors (a checkpoint
    live = guarded_tensors(session)[:len(good)]         # of torch.optim's RMSprop, older versions): a fresh guard
    if good and [t.shape for t in good] == [t.shape for t in live]:
        session.good = (live, [saved.to(t.device) for saved, t in zip(good, live)])
    return session
