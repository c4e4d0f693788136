"""Greedy rollouts of TorchRL envs and what every evaluation reads off them."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type


@torch.no_grad()
def greedy_rollout(env: EnvBase, policy, steps: int) -> TensorDictBase:
    """``steps`` steps of ``env`` with the deterministic ``policy``; td of shape ``[B, steps]``
    (rows that finish early restart, see :func:`first_episode_mask`)."""
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        return env.rollout(steps, policy, break_when_any_done=False, auto_reset=True)


def first_episode_mask(done: torch.Tensor) -> torch.Tensor:
    """[B, T] bool: steps up to and including each row's first ``done`` (all steps if none)."""
    done = done.reshape(done.shape[0], done.shape[1]).to(torch.int64)
    before = torch.cumsum(done, dim=1) - done  # dones strictly before each step
    return before == 0


def first_episode_rewards(td: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
    """``(episode reward per row, mask)`` of each row's first episode in a ``[B, T]`` rollout."""
    mask = first_episode_mask(td.get(("next", "done")))
    reward = td.get(("next", "reward")).reshape(mask.shape)
    return torch.where(mask, reward, torch.zeros_like(reward)).sum(1), mask
