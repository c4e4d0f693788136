"""TorchRL replay buffers over a loaded database, without copying its arrays.

:func:`make_replay_buffer` wraps the memory-mapped ``transitions`` TensorDict of a
:class:`~snake_rl.data.storage.TrajectoryDatabase` in a :class:`torchrl.data.TensorStorage`: the
storage's leaves ARE the memmap tensors (or views of them: a contiguous range of trajectories is a
slice), so nothing is read until a batch is sampled, and a batch reads only its rows. The writer is
:class:`~torchrl.data.replay_buffers.ImmutableDatasetWriter`: ``extend``/``add`` raise, so the
files cannot be changed through the buffer. Samples are moved to ``device`` by an appended
transform. The transition layout is in :mod:`snake_rl.data.schema` and ``docs/data.md``.
"""

from __future__ import annotations

from typing import Optional

import torch
from tensordict import TensorDictBase
from torchrl.data import TensorDictReplayBuffer, TensorStorage
from torchrl.data.replay_buffers import (
    ImmutableDatasetWriter,
    RandomSampler,
    SamplerWithoutReplacement,
    SliceSampler,
)

from snake_rl.data import schema
from snake_rl.data.storage import TrajectoryDatabase

SAMPLERS = ("random", "without_replacement", "episodes")


def transitions_view(
    db: TrajectoryDatabase,
    *,
    samples_per_episode: Optional[int] = None,
    trajectories=None,
    episode_end: str = "truncated",
) -> TensorDictBase:
    """The database's transitions, optionally re-sliced into other episodes and cut to some trajectories.

    Args:
        db: a loaded database.
        samples_per_episode: transitions per episode (default: the database's, e.g. the paper's
            100; 10 for the ablation); other values make new small ``done`` / ``episode_id`` tensors.
        trajectories: ``None`` (all), or a contiguous ``range`` / ``slice`` / ``(start, stop)`` of
            trajectory rows (a view of the memmap, no copy).
        episode_end: ``"truncated"`` (default) or ``"terminated"``; see :func:`schema.reslice_episodes`.
    Every leaf except the re-made episode flags shares memory with the memory-mapped files.
    """
    td = db.transitions
    spe = db.samples_per_episode if samples_per_episode is None else samples_per_episode
    if spe != db.samples_per_episode or episode_end != "truncated":
        td = schema.reslice_episodes(td, db.n_trajectories, db.n_samples, spe, episode_end)
    rows = schema.trajectory_range(db.n_trajectories, db.n_samples, trajectories)
    if rows != slice(0, db.n_trajectories * (db.n_samples - 1)):
        td = td[rows]
    return td


def make_replay_buffer(
    db: TrajectoryDatabase,
    batch_size: int,
    *,
    sampler: str = "random",
    samples_per_episode: Optional[int] = None,
    trajectories=None,
    episode_end: str = "truncated",
    slice_len: Optional[int] = None,
    drop_last: bool = True,
    device: Optional[torch.device | str] = None,
    seed: Optional[int] = None,
) -> TensorDictReplayBuffer:
    """A :class:`TensorDictReplayBuffer` of the database's transitions (see :func:`transitions_view`).

    Args:
        db: a loaded database (:func:`snake_rl.data.load_database`).
        batch_size: transitions per sample (>= 1).
        sampler: ``"random"`` (uniform with replacement), ``"without_replacement"`` (epochs:
            ``for batch in rb`` visits every transition once per pass) or ``"episodes"`` (a
            :class:`SliceSampler` returning ``batch_size // slice_len`` runs of ``slice_len``
            consecutive transitions of one episode each; episodes shorter than ``slice_len`` are never drawn).
        samples_per_episode, trajectories, episode_end: as :func:`transitions_view`.
        slice_len: consecutive transitions per run for ``sampler="episodes"`` (default: the
            episode length; must divide ``batch_size``).
        drop_last: for ``"without_replacement"``: drop the last incomplete batch of an epoch.
        device: where sampled batches go (the storage stays on the CPU, memory-mapped).
        seed: seeds the storage's random generator (reproducible sampling).
    """
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
        raise ValueError(f"batch_size must be an integer >= 1, got {batch_size!r}")
    if sampler not in SAMPLERS:
        raise ValueError(f"sampler must be one of {SAMPLERS}, got {sampler!r}")
    td = transitions_view(
        db, samples_per_episode=samples_per_episode, trajectories=trajectories, episode_end=episode_end
    )
    if batch_size > td.shape[0] and sampler == "without_replacement" and drop_last:
        raise ValueError(f"batch_size {batch_size} exceeds the {td.shape[0]} transitions (drop_last=True)")
    if sampler == "random":
        smp = RandomSampler()
    elif sampler == "without_replacement":
        smp = SamplerWithoutReplacement(drop_last=drop_last)
    else:
        spe = db.samples_per_episode if samples_per_episode is None else samples_per_episode
        sl = spe if slice_len is None else slice_len
        if isinstance(sl, bool) or not isinstance(sl, int) or not 1 <= sl <= spe:
            raise ValueError(f"slice_len must be an integer in [1, {spe}] (samples_per_episode), got {sl!r}")
        if batch_size % sl:
            raise ValueError(f"batch_size ({batch_size}) must be a multiple of slice_len ({sl})")
        smp = SliceSampler(slice_len=sl, traj_key="episode_id", strict_length=True)
    generator = torch.Generator().manual_seed(int(seed)) if seed is not None else None
    rb = TensorDictReplayBuffer(
        storage=TensorStorage(td),
        sampler=smp,
        writer=ImmutableDatasetWriter(),
        batch_size=batch_size,
        generator=generator,
    )
    if device is not None and torch.device(device) != torch.device("cpu"):
        dev = torch.device(device)
        rb.append_transform(lambda batch: batch.to(dev, non_blocking=True))
    return rb


__all__ = ["make_replay_buffer", "transitions_view", "SAMPLERS"]
