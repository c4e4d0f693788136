"""Atomic checkpoints: ``torch.save`` to a temporary file in the same folder, fsync, then
``os.replace`` onto ``<run dir>/checkpoints/last.pt``, so a kill at any moment leaves either the
previous good checkpoint or the new one, never a partial file.

A checkpoint holds the agent (actor, critic, their targets, optimisers, exploration state),
the replay buffer (storage contents, writer position, sampler), the RNG states (torch, numpy,
python, the env's generators) and the loop's counters and histories.
"""

from __future__ import annotations

import os
import random
from typing import Dict, Optional

import numpy as np
import torch

CHECKPOINT_DIR = "checkpoints"
CHECKPOINT_NAME = "last.pt"
BEST_NAME = "best.pt"


def checkpoint_path(run_dir: str) -> str:
    return os.path.join(run_dir, CHECKPOINT_DIR, CHECKPOINT_NAME)


def best_checkpoint_path(run_dir: str) -> str:
    """``RUN_DIR/checkpoints/best.pt`` (``train.keep_best``: the agent of the best evaluation)."""
    return os.path.join(run_dir, CHECKPOINT_DIR, BEST_NAME)


def save_atomic(obj, path: str) -> None:
    """Write ``obj`` with torch.save to ``path`` atomically (temp file + fsync + os.replace)."""
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = f"{path}.tmp.{os.getpid()}"
    with open(tmp, "wb") as fh:
        torch.save(obj, fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def load(path: str) -> dict:
    return torch.load(path, map_location="cpu", weights_only=False)


def rng_state(generators: Dict[str, torch.Generator]) -> dict:
    state = {
        "torch": torch.get_rng_state(),
        "numpy": np.random.get_state(),
        "python": random.getstate(),
        "env": {name: g.get_state() for name, g in generators.items()},
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict, generators: Optional[Dict[str, torch.Generator]] = None) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
    if generators is not None:
        missing = sorted(set(state["env"]) - set(generators))
        if missing:
            raise RuntimeError(f"checkpoint has env generators {missing} that the env does not have")
        for name, g in generators.items():
            g.set_state(state["env"][name])


def buffer_state(rb) -> dict:
    """The filled part of a replay buffer (in storage order), its writer position and sampler state.

    Smaller than ``rb.state_dict()``, which stores the whole preallocated storage.
    """
    n = len(rb)
    data = None
    if n:
        data = rb[:]
        data = data.exclude("index") if "index" in data.keys() else data
        data = data.clone().cpu()
    return {"data": data, "writer": rb._writer.state_dict(), "sampler": rb._sampler.state_dict()}


def load_buffer_state(rb, state: dict) -> None:
    """Refill an empty replay buffer from :func:`buffer_state` (same layout, cursor and sampler)."""
    if len(rb):
        raise RuntimeError("load_buffer_state needs an empty replay buffer")
    if state["data"] is not None:
        rb.extend(state["data"])
    rb._writer.load_state_dict(state["writer"])
    rb._sampler.load_state_dict(state["sampler"])
