"""Symmetry augmentation of replay samples (``buffer.augment``).

A task whose MDP is invariant under a linear reflection ``s -> S s``, ``a -> A a`` (same reward,
and the reflected transition is as probable as the original: ``P(S s' | S s, A a) = P(s' | s, a)``)
can double its data for free: a transition ``(s, a, r, s')`` is then also a valid transition
``(S s, A a, r, S s')``. :class:`RandomReflection` is a TorchRL transform appended to the replay
buffer (``rb.append_transform``): on every sample it reflects each row with probability ``p``
(independent draws from torch's global generator, so a seeded run is reproducible), leaving
everything else (rewards, done flags) as they are. With ``p = 0.5`` the sampled distribution is
the symmetrised one: the critic is fitted to a value function with ``Q(S s, A a) = Q(s, a)``, the
symmetry the true one has. ``S`` and ``A`` are diagonal sign vectors here (a mirror of the arm).

The task supplies the signs (:meth:`snake_rl.tasks.base.Task.reflection`); for the snake arm it is
the mirror of every yaw angle (``docs/training.md``, "Symmetry augmentation").
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import torch
from tensordict import TensorDictBase
from torchrl.envs import Transform


class Reflection(NamedTuple):
    """A reflection of a task's MDP as diagonal sign vectors: ``observation * obs_sign``, ``action * action_sign``."""

    obs_sign: Sequence[float]
    action_sign: Sequence[float]


class RandomReflection(Transform):
    """Reflect each sampled transition with probability ``p`` (a replay-buffer transform).

    ``observation`` and ``("next", "observation")`` are multiplied by ``reflection.obs_sign``,
    ``action`` by ``reflection.action_sign``, in the rows drawn; the input TensorDict is modified in
    place and returned (a replay buffer's sample is a fresh copy of the stored rows).
    """

    OBS_KEYS = ("observation", ("next", "observation"))
    ACTION_KEY = "action"

    def __init__(self, reflection: Reflection, p: float = 0.5) -> None:
        super().__init__(in_keys=[], out_keys=[])
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"RandomReflection: p must be in [0, 1], got {p}")
        self.p = float(p)
        self.obs_sign = torch.as_tensor(reflection.obs_sign, dtype=torch.float64)
        self.action_sign = torch.as_tensor(reflection.action_sign, dtype=torch.float64)
        for name, sign in (("obs_sign", self.obs_sign), ("action_sign", self.action_sign)):
            if sign.dim() != 1 or not bool(((sign == 1) | (sign == -1)).all()):
                raise ValueError(f"RandomReflection: {name} must be a vector of +1 / -1, got {sign.tolist()}")

    def _flip(self, td: TensorDictBase, key, sign: torch.Tensor, rows: torch.Tensor) -> None:
        x = td.get(key)
        if x.shape[-1] != sign.shape[0]:
            raise ValueError(
                f"RandomReflection: {key!r} has {x.shape[-1]} entries, the reflection's signs {sign.shape[0]}"
            )
        td.set(key, torch.where(rows, x * sign.to(x), x))

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        n = tensordict.batch_size[0]
        rows = (torch.rand(n, device=tensordict.device) < self.p).unsqueeze(-1)
        for key in self.OBS_KEYS:
            self._flip(tensordict, key, self.obs_sign, rows)
        self._flip(tensordict, self.ACTION_KEY, self.action_sign, rows)
        return tensordict

    def __repr__(self) -> str:
        return f"{type(self).__name__}(p={self.p}, obs_sign={self.obs_sign.tolist()}, action_sign={self.action_sign.tolist()})"
