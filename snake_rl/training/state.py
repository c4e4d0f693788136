"""The training loop's state besides the modules: counters and histories (what a checkpoint stores),
the replay buffer, the global seeds, and the JSON form of the run summary."""

from __future__ import annotations

import math
import random
from collections import deque
from typing import Optional

import numpy as np
import torch
from omegaconf import DictConfig
from torchrl.data import LazyMemmapStorage, LazyTensorStorage, TensorDictReplayBuffer

from snake_rl.agents.fast_update import STEPS_KEY  # a transition's n-step horizon (TorchRL's MultiStep key)
from snake_rl.data.augment import RandomReflection
from snake_rl.tasks import get_task

#: The keys of a stored transition.
TRANSITION_KEYS = (
    "observation",
    "action",
    ("next", "observation"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
    ("next", "truncated"),
)


def transition_keys(n_steps: int = 1) -> tuple:
    """The keys stored per transition: :data:`TRANSITION_KEYS`, and ``STEPS_KEY`` with n-step returns."""
    return TRANSITION_KEYS + ((STEPS_KEY,) if n_steps > 1 else ())


def seed_everything(seed: int) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    random.seed(seed)


def make_buffer(cfg: DictConfig, device: torch.device, capacity: Optional[int] = None) -> TensorDictReplayBuffer:
    """The run's replay buffer (``cfg.buffer``): samples on ``device``, mirrored by the task's
    reflection when ``buffer.augment=reflection`` (:class:`~snake_rl.data.augment.RandomReflection`)."""
    cap = int(capacity or cfg.buffer.capacity)
    if cfg.buffer.storage == "lazy_memmap":
        rb = TensorDictReplayBuffer(storage=LazyMemmapStorage(cap), batch_size=cfg.agent.batch_size)
        rb.append_transform(lambda td: td.to(device))
    else:
        rb = TensorDictReplayBuffer(storage=LazyTensorStorage(cap, device=device), batch_size=cfg.agent.batch_size)
    if cfg.buffer.get("augment", "none") == "reflection":
        rb.append_transform(RandomReflection(get_task(cfg.env.kind).reflection(cfg.env)))
    return rb


class LoopState:
    """Counters and histories of the loop (what the checkpoint stores besides modules and RNG)."""

    def __init__(self, window: int) -> None:
        self.episodes = 0
        self.iteration = 0
        self.frames = 0
        self.rewards: deque = deque(maxlen=window)
        self.evals_done: list[int] = []
        self.last_ckpt_episode = 0
        self.wall_offset = 0.0
        self.cpu_offset = 0.0
        self.stopped_by_reward = False
        self.wandb_id: Optional[str] = None
        self.best_score: Optional[float] = None  # train.keep_best: the best evaluation so far
        self.best_episode: Optional[int] = None

    def state_dict(self) -> dict:
        d = dict(vars(self))
        d["rewards"] = list(self.rewards)
        return d

    def load_state_dict(self, d: dict) -> None:
        rewards = d.pop("rewards")
        vars(self).update(d)
        self.rewards.extend(rewards)


def jsonable(obj):
    """NaN/inf floats as None, so summary.json is standard JSON."""
    if isinstance(obj, dict):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
