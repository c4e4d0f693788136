"""Layout of the PID trajectory database: sample keys, transition keys, episode slicing.

A database holds two TensorDicts (``docs/data.md`` has the full table):

``samples``, batch ``(n_trajectories, T)``: one row per trajectory, one column per sample
(every ``sample_dt`` seconds of the closed-loop run):

    t s | x_des, x_meas, x_set, x_tip (3,) m | q, qd, q_ref, torque (2N,) | trajectory_id, episode_id, sample_index

(``x_meas`` is the tip the sensor reports: the true tip ``x_tip`` plus the sensor noise.)

``transitions``, batch ``(n_trajectories * (T - 1),)``, trajectory-major (the ``T - 1`` transitions
of trajectory 0 first): transition ``k`` of a trajectory goes from sample ``k`` to sample ``k + 1``:

    observation            = x_meas[k]
    action                 = x_set[k]  (the set-point given to the controller: the desired tip,
                                         or its exploratory perturbation; see ``action_key``)
    desired                = x_des[k]
    ("next", "observation") = x_meas[k + 1]
    ("next", "reward")     = -|action - desired|  (Euclidean norm, shape (1,))
    ("next", "done") = ("next", "truncated") = True on the last transition of an episode
    ("next", "terminated") = False (episodes end by a time limit; the next observation is real)
    t, trajectory_id, episode_id, sample_index   (of sample k)

An episode is ``samples_per_episode`` consecutive transitions of one trajectory: transition ``k``
belongs to episode ``k // samples_per_episode`` of its trajectory (the last episode of a trajectory
is shorter when ``T - 1`` is not a multiple). The global ``episode_id`` is
``trajectory_id * episodes_per_trajectory + k // samples_per_episode``.

The key tables (:data:`SAMPLE_VECTORS`, :data:`SAMPLE_SCALARS`, :data:`SAMPLE_INDICES`,
:data:`ACTION_KEYS`, :data:`DONE_KEYS`) and :func:`check_samples_per_episode` are defined in the
torch-free :mod:`snake_rl.data.sample_keys` and re-exported here.
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
from tensordict import TensorDict, TensorDictBase

from snake_rl.data.sample_keys import (
    ACTION_KEYS,
    DONE_KEYS,
    SAMPLE_INDICES,
    SAMPLE_SCALARS,
    SAMPLE_VECTORS,
    check_samples_per_episode,
)


def sample_layout(n_trajectories: int, n_samples: int, n_dof: int, dtype: torch.dtype) -> dict:
    """Expected ``{key: (shape, dtype)}`` of every ``samples`` array (keys as "a/b" paths)."""
    lead = (n_trajectories, n_samples)
    out = {}
    for key, kind in SAMPLE_VECTORS.items():
        out[key] = (lead + ((3,) if kind == "3" else (n_dof,)), dtype)
    for key in SAMPLE_SCALARS:
        out[key] = (lead, dtype)
    for key in SAMPLE_INDICES:
        out[key] = (lead, torch.int64)
    return out


def transition_layout(n_transitions: int, dtype: torch.dtype) -> dict:
    """Expected ``{key: (shape, dtype)}`` of every ``transitions`` array (keys as "a/b" paths)."""
    n = (n_transitions,)
    out = {
        "observation": (n + (3,), dtype),
        "action": (n + (3,), dtype),
        "desired": (n + (3,), dtype),
        "next/observation": (n + (3,), dtype),
        "next/reward": (n + (1,), dtype),
        "t": (n, dtype),
    }
    for key in DONE_KEYS:
        out[f"next/{key}"] = (n + (1,), torch.bool)
    for key in SAMPLE_INDICES:
        out[key] = (n, torch.int64)
    return out


def episodes_per_trajectory(n_samples: int, samples_per_episode: int) -> int:
    """Number of episodes in one trajectory of ``n_samples`` samples: ceil((T - 1) / samples_per_episode)."""
    check_samples_per_episode(samples_per_episode, n_samples)
    return math.ceil((n_samples - 1) / samples_per_episode)


def episode_index(n_trajectories: int, n_samples: int, samples_per_episode: int) -> torch.Tensor:
    """Global episode id of every sample, ``(n_trajectories, T)`` int64.

    Sample ``k`` belongs to the episode of transition ``k``; the last sample (only ever a next
    observation) belongs to the last episode.
    """
    n_ep = episodes_per_trajectory(n_samples, samples_per_episode)
    local = (torch.arange(n_samples) // samples_per_episode).clamp(max=n_ep - 1)
    traj = torch.arange(n_trajectories).unsqueeze(-1)
    return traj * n_ep + local


def episode_end_flags(n_trajectories: int, n_samples: int, samples_per_episode: int) -> torch.Tensor:
    """``(n_trajectories * (T - 1), 1)`` bool: True on the last transition of every episode."""
    check_samples_per_episode(samples_per_episode, n_samples)
    k = torch.arange(n_samples - 1)
    last = ((k + 1) % samples_per_episode == 0) | (k == n_samples - 2)
    return last.expand(n_trajectories, -1).reshape(-1, 1).clone()


def episode_slices(n_trajectories: int, n_samples: int, samples_per_episode: int) -> list[tuple[int, int, int]]:
    """``[(trajectory, start, stop), ...]``: the transitions ``start:stop`` of each episode, in order.

    ``start``/``stop`` index the trajectory's own transitions (0 .. T - 2); add
    ``trajectory * (T - 1)`` for the flat ``transitions`` index.
    """
    n_ep = episodes_per_trajectory(n_samples, samples_per_episode)
    out = []
    for i in range(n_trajectories):
        for e in range(n_ep):
            out.append((i, e * samples_per_episode, min((e + 1) * samples_per_episode, n_samples - 1)))
    return out


def make_transitions(samples: TensorDictBase, samples_per_episode: int, action_key: str = "x_set") -> TensorDict:
    """The flat ``transitions`` TensorDict of a ``(n_trajectories, T)`` ``samples`` TensorDict.

    Args:
        samples: batch ``(n_trajectories, T)`` with the keys of :data:`SAMPLE_VECTORS` (q, qd,
            torque are not needed here), ``t`` and the :data:`SAMPLE_INDICES`.
        samples_per_episode: transitions per episode, in [1, T - 1].
        action_key: ``"x_set"`` (the controller's set-point, default) or ``"x_des"``.
    """
    if action_key not in ACTION_KEYS:
        raise ValueError(f"action_key must be one of {ACTION_KEYS}, got {action_key!r}")
    if samples.batch_dims != 2:
        raise ValueError(
            f"samples must have batch dims (n_trajectories, T), got batch_size {tuple(samples.batch_size)}"
        )
    n_traj, n_samples = samples.batch_size
    check_samples_per_episode(samples_per_episode, n_samples)
    n = n_traj * (n_samples - 1)

    def now(key):
        x = samples.get(key)[:, :-1]
        return x.reshape(n, *x.shape[2:])

    def nxt(key):
        x = samples.get(key)[:, 1:]
        return x.reshape(n, *x.shape[2:])

    action, desired = now(action_key), now("x_des")
    reward = -torch.linalg.vector_norm(action - desired, dim=-1, keepdim=True)
    end = episode_end_flags(n_traj, n_samples, samples_per_episode)
    td = TensorDict(
        {
            "observation": now("x_meas"),
            "action": action,
            "desired": desired,
            "t": now("t"),
            "next": {
                "observation": nxt("x_meas"),
                "reward": reward,
                "done": end.clone(),
                "truncated": end.clone(),
                "terminated": torch.zeros_like(end),
            },
        },
        batch_size=[n],
    )
    for key in SAMPLE_INDICES:
        td.set(key, now(key))
    return td


def reslice_episodes(
    transitions: TensorDictBase,
    n_trajectories: int,
    n_samples: int,
    samples_per_episode: int,
    episode_end: str = "truncated",
) -> TensorDict:
    """A shallow copy of ``transitions`` with episodes of ``samples_per_episode`` transitions.

    Only the small ``episode_id`` and ``("next", done / truncated / terminated)`` tensors are new;
    every other leaf is the same tensor (the same memory) as in ``transitions``.

    Args:
        episode_end: ``"truncated"`` (default: the episode ends by its time limit, ``terminated``
            stays False so value targets bootstrap from the real next observation) or
            ``"terminated"`` (also set ``terminated`` at episode ends: no bootstrapping across them).
    """
    if episode_end not in ("truncated", "terminated"):
        raise ValueError(f"episode_end must be 'truncated' or 'terminated', got {episode_end!r}")
    expected = n_trajectories * (n_samples - 1)
    if transitions.batch_size != torch.Size([expected]):
        raise ValueError(
            f"transitions must have batch_size [{expected}] for {n_trajectories} x {n_samples} samples, "
            f"got {tuple(transitions.batch_size)}"
        )
    end = episode_end_flags(n_trajectories, n_samples, samples_per_episode)
    ids = episode_index(n_trajectories, n_samples, samples_per_episode)[:, :-1].reshape(-1)
    out = transitions.copy()  # shallow: same leaves
    nxt = out.get("next").copy()
    nxt.set("done", end)
    nxt.set("truncated", end.clone())
    nxt.set("terminated", end.clone() if episode_end == "terminated" else torch.zeros_like(end))
    out.set("next", nxt)
    out.set("episode_id", ids)
    return out


def trajectory_range(n_trajectories: int, n_samples: int, trajectories) -> slice:
    """The flat ``transitions`` slice of a contiguous range of trajectories (a view, no copy).

    Args:
        trajectories: ``None`` (all), a ``range``/``slice`` with step 1, or a ``(start, stop)`` pair;
            negative bounds count from the end.
    """
    if trajectories is None:
        start, stop = 0, n_trajectories
    elif isinstance(trajectories, (range, slice)):
        if trajectories.step not in (None, 1):
            raise ValueError(f"trajectories must be a contiguous range (step 1), got {trajectories!r}")
        start, stop, _ = slice(trajectories.start, trajectories.stop).indices(n_trajectories)
    elif (
        isinstance(trajectories, Sequence) and len(trajectories) == 2 and all(isinstance(v, int) for v in trajectories)
    ):
        start, stop, _ = slice(*trajectories).indices(n_trajectories)
    else:
        raise ValueError(
            f"trajectories must be None, a range/slice of step 1 or a (start, stop) pair, got {trajectories!r}"
        )
    if stop <= start:
        raise ValueError(f"trajectories {trajectories!r} selects no trajectory of {n_trajectories}")
    per = n_samples - 1
    return slice(start * per, stop * per)
