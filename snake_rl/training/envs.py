"""Env factory of the training loop, dispatching on ``cfg.env.kind``.

An env kind registers, once at import:

- :func:`register_env` ``(kind, factory, episode_steps)``: ``factory(env_cfg, batch_size, device,
  seed) -> EnvBase`` builds the batched base env (``batch_size=[B]``, keys ``observation``,
  ``action`` with a bounded spec, ``reward``, ``done``/``terminated``/``truncated``, a
  ``torch.Generator`` attribute seeded by ``seed``); ``episode_steps(env_cfg) -> int`` is the
  length of one full episode (the collection length of one training iteration);
- :func:`register_offline_data` ``(kind, fn)`` (for ``train.offline=true``):
  ``fn(cfg, device) -> TensorDict`` of transitions with batch dims ``[N]`` and the keys
  ``observation``, ``action``, ``("next", "observation")``, ``("next", "reward")``,
  ``("next", "done")``, ``("next", "terminated")``;
- an evaluator (:func:`snake_rl.training.evaluation.register_evaluator`), a config schema and a
  range check (:func:`snake_rl.config.register_env_schema`, ``register_env_validator``).

A module that registers a kind goes into :data:`snake_rl.config.ENV_KIND_MODULES`, imported
with :mod:`snake_rl.config`. :func:`make_env` adds the transforms the loop needs on top of the
base env: ``InitTracker`` (``is_init``, which resets the OU noise per episode) and ``RewardSum``
(``episode_reward``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Dict, Optional

import torch
from torchrl.envs import Compose, EnvBase, InitTracker, RewardSum, TransformedEnv

EnvFactory = Callable[..., EnvBase]


@dataclass
class EnvKind:
    factory: EnvFactory
    episode_steps: Callable[[object], int]


_ENV_KINDS: Dict[str, EnvKind] = {}
_OFFLINE_DATA: Dict[str, Callable] = {}


def register_env(kind: str, factory: EnvFactory, episode_steps: Callable[[object], int]) -> None:
    """Register the base-env ``factory`` and the ``episode_steps`` function of env ``kind``."""
    _ENV_KINDS[kind] = EnvKind(factory, episode_steps)


def register_offline_data(kind: str, fn: Callable) -> None:
    """Register the offline transition data set of env ``kind`` (see the module docstring)."""
    _OFFLINE_DATA[kind] = fn


def _kind(cfg) -> EnvKind:
    kind = cfg.env.kind
    if kind not in _ENV_KINDS:
        raise ValueError(f"env.kind {kind!r} has no registered env factory; registered: {sorted(_ENV_KINDS)}")
    return _ENV_KINDS[kind]


def make_base_env(cfg, batch_size: int, device: torch.device | str = "cpu", seed: Optional[int] = None) -> EnvBase:
    """The registered base env of ``cfg.env.kind`` with ``batch_size=[batch_size]``."""
    return _kind(cfg).factory(cfg.env, int(batch_size), torch.device(device), seed)


def make_env(cfg, batch_size: int, device: torch.device | str = "cpu", seed: Optional[int] = None) -> TransformedEnv:
    """Base env of ``cfg.env.kind`` + ``InitTracker`` + ``RewardSum`` (keys ``is_init``, ``episode_reward``)."""
    base = make_base_env(cfg, batch_size, device, seed)
    return TransformedEnv(base, Compose(InitTracker(), RewardSum()))


def episode_steps(cfg) -> int:
    """Steps of one full episode of ``cfg.env`` (e.g. ``max_steps`` of the snake arm)."""
    return int(_kind(cfg).episode_steps(cfg.env))


def offline_data(cfg, device: torch.device | str = "cpu"):
    """The offline transitions of ``cfg.env.kind`` (``train.offline=true``)."""
    kind = cfg.env.kind
    if kind not in _OFFLINE_DATA:
        raise ValueError(f"train.offline=true needs an offline data set for env.kind {kind!r}; "
                         f"kinds with one: {sorted(_OFFLINE_DATA)}")
    return _OFFLINE_DATA[kind](cfg, torch.device(device))


def sample_time(env_cfg) -> Optional[float]:
    """The env's sample time when its config has a ``dt`` field (OU's dt), else None."""
    return float(env_cfg.dt) if "dt" in env_cfg and env_cfg.dt is not None else None


def generators(env: EnvBase) -> Dict[str, torch.Generator]:
    """The ``torch.Generator`` objects of the base env (attributes, and attributes of attributes),
    by attribute path: what a checkpoint saves to restore the env's random stream."""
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


# ----------------------------------------------------------------------------- snake_arm
def _snake_arm_factory(env_cfg, batch_size: int, device: torch.device, seed: Optional[int]) -> EnvBase:
    from snake_rl.config import snake_arm_options  # lazy: snake_rl.config imports the env-kind modules,
    from snake_rl.envs import SnakeEnv  # which import this module

    dtype = {"float32": torch.float32, "float64": torch.float64}[env_cfg.dtype]
    return SnakeEnv(batch_size=[batch_size], device=device, dtype=dtype, seed=seed, **snake_arm_options(env_cfg))


register_env("snake_arm", _snake_arm_factory, lambda env_cfg: env_cfg.max_steps)
