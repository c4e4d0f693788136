"""What the tasks built on a trajectory database share (``dataset_tracking``, ``closed_loop_tracking``):
the run's database, its row split, its rows' desired paths, the trajectories of a closed-loop
evaluation, and :class:`DatabaseTask`, whose :meth:`~DatabaseTask.prepare` builds a missing cached database.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import torch

from snake_rl.data.build import make_arm
from snake_rl.data.cache import cached_database, ensure_database
from snake_rl.envs.dataset_tracking import split_rows
from snake_rl.errors import ConfigError
from snake_rl.evaluation.tracking import load_trajectory_file
from snake_rl.tasks.base import Task
from snake_rl.tasks.spec import DEFAULT_TRAJECTORIES
from snake_rl.trajectories import CatmullRom
from snake_rl.trajectories.sets import TrajectorySetConfig, make_trajectory_set

#: Largest difference (m) between a regenerated trajectory and the database's x_des to accept it.
MATCH_TOL = 1e-5


def database(env_cfg):
    """The database of an env config: ``env.database``, or the cache directory of its build config
    (:func:`~snake_rl.data.cache.database_dir`), loaded through the LRU of loaded databases. Never
    builds: a missing cached database raises :class:`~snake_rl.data.DatabaseError` (the training
    entry point builds it first, :meth:`DatabaseTask.prepare`)."""
    return cached_database(env_cfg.database, int(env_cfg.build_n_trajectories), env_cfg.build_overrides)


def rows(env_cfg, n_trajectories: int) -> tuple[list[int], list[int]]:
    """``(train rows, held-out rows)`` of an env config (:func:`split_rows`; errors name the env field)."""
    train = env_cfg.train_trajectories
    held = env_cfg.heldout_trajectories
    try:
        return split_rows(n_trajectories, None if train is None else list(train), None if held is None else list(held))
    except ValueError as exc:
        raise ConfigError(f"config field env.{exc}") from exc


def database_trajectories(db, rows_: list[int], dyn) -> tuple[list, list[str]]:
    """The desired paths of database rows: the build's own trajectories regenerated from its config
    when they reproduce the stored ``x_des`` (within :data:`MATCH_TOL`), else a Catmull-Rom spline
    through the stored ``x_des`` samples (the generator may have changed since the build).
    Returns ``(trajectories, sources)``, ``sources[i]`` ``"regenerated"`` or ``"spline through x_des"``."""
    build = db.meta["config"]
    try:
        regen, _, _ = make_trajectory_set(
            build["n_trajectories"],
            dyn.params.reach,
            float(build["duration"]),
            build["seed"],
            TrajectorySetConfig.from_dict(build.get("trajectories")),
        )
    except Exception:  # a generator that no longer accepts the stored config
        regen = []
    t = db.samples.get("t")[0].to(torch.float64)
    out, sources = [], []
    for r in rows_:
        x_des = db.samples.get("x_des")[r].to(torch.float64)
        if r < len(regen) and float((regen[r].positions(t) - x_des).abs().max()) < MATCH_TOL:
            out.append(regen[r])
            sources.append("regenerated")
        else:
            out.append(CatmullRom(x_des, knot_dt=float(db.sample_dt)))
            sources.append("spline through x_des")
    return out, sources


def evaluation_trajectories(env_cfg, db, selection: Optional[str], path: Optional[Path]) -> list:
    """``[(name, Trajectory, duration)]`` of a closed-loop evaluation: the database rows of
    ``selection`` (``--rows``: ``heldout``, ``train``, ``all`` or comma-separated rows), else the
    trajectory file ``path`` (``--trajectories``; default :data:`DEFAULT_TRAJECTORIES`)."""
    train, held = rows(env_cfg, db.n_trajectories)
    if selection is None:
        return load_trajectory_file(path or DEFAULT_TRAJECTORIES)
    selected = {"heldout": held, "train": train, "all": list(range(db.n_trajectories))}.get(selection)
    if selected is None:
        try:
            selected = [int(r) for r in selection.split(",")]
        except ValueError:
            raise ConfigError(
                f"--rows must be heldout, train, all or comma-separated row numbers, got {selection!r}"
            ) from None
    if not selected or any(not 0 <= r < db.n_trajectories for r in selected):
        raise ConfigError(f"--rows {selection}: select rows in [0, {db.n_trajectories - 1}] (the run holds out {held})")
    trs, _ = database_trajectories(db, selected, make_arm(db.meta["config"]))
    names = db.trajectory_names
    dur = float(db.meta["config"]["duration"])
    return [(f"row {r}: {names[r] if r < len(names) else r}", tr, dur) for r, tr in zip(selected, trs)]


class DatabaseTask(Task):
    """A task on a trajectory database (``env.database`` or the cache of ``env.build_*``)."""

    def prepare(self, cfg, progress: bool = True) -> None:
        """With ``env.database`` null: build the cache directory of ``env.build_n_trajectories`` and
        ``env.build_overrides`` when it is missing (:func:`~snake_rl.data.cache.ensure_database`:
        in this process, under the cache's file lock, with the build's progress bar)."""
        if not cfg.env.database:
            ensure_database(int(cfg.env.build_n_trajectories), cfg.env.build_overrides, progress=progress)
