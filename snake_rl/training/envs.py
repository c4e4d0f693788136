"""The training loop's envs: the task's base env (:mod:`snake_rl.tasks`) with the transforms the
loop needs, ``InitTracker`` (``is_init``, which resets the OU noise per episode) and ``RewardSum``
(``episode_reward``), and the env's random generators (what a checkpoint saves)."""

from __future__ import annotations

from typing import Dict, Optional

import torch
from torchrl.envs import Compose, EnvBase, InitTracker, RewardSum, TransformedEnv

from snake_rl.tasks import get_task


def make_base_env(cfg, batch_size: int, device: torch.device | str = "cpu", seed: Optional[int] = None) -> EnvBase:
    """The task's base env of ``cfg.env`` with ``batch_size=[batch_size]`` (no transforms)."""
    return get_task(cfg.env.kind).make_env(cfg.env, int(batch_size), torch.device(device), seed)


def make_env(cfg, batch_size: int, device: torch.device | str = "cpu", seed: Optional[int] = None) -> TransformedEnv:
    """The base env of ``cfg.env.kind`` + ``InitTracker`` + ``RewardSum`` (keys ``is_init``, ``episode_reward``)."""
    return TransformedEnv(make_base_env(cfg, batch_size, device, seed), Compose(InitTracker(), RewardSum()))


def generators(env: Optional[EnvBase]) -> Dict[str, torch.Generator]:
    """The ``torch.Generator`` objects of the base env (attributes, and attributes of attributes),
    by attribute path: what a checkpoint saves to restore the env's random stream (none without an env)."""
    if env is None:
        return {}
    base = env.base_env if isinstance(env, TransformedEnv) else env
    found: Dict[str, torch.Generator] = {}
    for name, value in sorted(vars(base).items()):
        if isinstance(value, torch.Generator):
            found[name] = value
        elif hasattr(value, "__dict__") and not isinstance(value, (torch.nn.Module, torch.Tensor, type)):
            for sub, v in sorted(vars(value).items()):
                if isinstance(v, torch.Generator):
                    found[f"{name}.{sub}"] = v
    return found
