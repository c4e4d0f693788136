"""The ``dataset_tracking`` env kind of the training entry: config schema, database, factory.

* :class:`DatasetTrackingEnvConfig`: the structured config of ``conf/env/dataset_tracking.yaml``
  (registered as ``env/dataset_tracking_schema``), with its range check;
* :func:`resolve_database`: the configured database, or the cached automatic build;
* :func:`make_dataset_env`: the batched :class:`~snake_rl.envs.dataset_tracking.DatasetTrackingEnv`
  on the train (or held-out) trajectories;
* :func:`register`: registers all of it with :mod:`snake_rl.config` and :mod:`snake_rl.training`
  (env factory, episode length, the data-set evaluator, the offline data set of ``agent=td3bc``).
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional

import torch

from snake_rl.config import EnvConfig
from snake_rl.envs.dataset_tracking import START_MODES, WORKSPACE_MODES, DatasetTrackingEnv, split_trajectories

# ---------------------------------------------------------------------- config (cfg.env.kind)
KIND = "dataset_tracking"
#: Environment variable naming the cache directory of automatically built databases.
CACHE_ENV = "SNAKE_RL_CACHE"
#: Cache directory used when ``$SNAKE_RL_CACHE`` is unset.
DEFAULT_CACHE = "~/.cache/snake_rl"


@dataclass
class DatasetTrackingEnvConfig(EnvConfig):
    """``conf/env/dataset_tracking.yaml``: the data-driven env (:class:`DatasetTrackingEnv`).

    Fields:
        database: path of a database directory (``python -m snake_rl.data.build``); ``None``: the
            cache ``$SNAKE_RL_CACHE`` (default ``~/.cache/snake_rl``) ``/pid_db_n<build_n_trajectories>``,
            built there automatically when missing.
        build_n_trajectories: trajectories of the automatic build (a small default build).
        build_overrides: extra ``key=value`` overrides of the automatic build command.
        samples_per_episode: the paper's 100 (ablation: 10).
        start: ``random`` or ``aligned`` episode starts.
        train_trajectories: database rows to train on (``None``: every row not held out).
        heldout_trajectories: rows kept for evaluation only (negative: from the end).
        workspace, workspace_margin: the action box (:func:`workspace_box`); ``reach`` mode uses
            the arm's reach stored in the database metadata.
        eval_rows_plot: how many train rows get a Figure-12 plot at each evaluation.
        dtype: ``float32`` or ``float64``.
    """

    kind: str = KIND
    database: Optional[str] = None
    build_n_trajectories: int = 8
    build_overrides: Dict[str, Any] = field(default_factory=dict)
    samples_per_episode: int = 100
    start: str = "random"
    train_trajectories: Optional[List[int]] = None
    heldout_trajectories: List[int] = field(default_factory=list)
    workspace: str = "data"
    workspace_margin: float = 0.05
    eval_rows_plot: int = 1
    dtype: str = "float32"


def default_database_dir(env_cfg) -> Path:
    """The cache directory of the automatic build of ``env_cfg`` (see :class:`DatasetTrackingEnvConfig`)."""
    root = Path(os.environ.get(CACHE_ENV) or DEFAULT_CACHE).expanduser()
    name = f"pid_db_n{int(env_cfg.build_n_trajectories)}"
    overrides = _build_overrides(env_cfg)
    if overrides:
        name += "_" + hashlib.sha1(" ".join(overrides).encode()).hexdigest()[:10]
    return root / name


def _build_overrides(env_cfg) -> list[str]:
    extra = env_cfg.get("build_overrides") if hasattr(env_cfg, "get") else getattr(env_cfg, "build_overrides", {})
    return [f"{k}={v}" for k, v in sorted(dict(extra or {}).items())]


def resolve_database(env_cfg, build: bool = True):
    """Load the database of ``env_cfg`` (a :class:`~snake_rl.data.TrajectoryDatabase`).

    With ``database: null`` the cache directory (:func:`default_database_dir`) is used and, when it
    holds no database yet and ``build``, filled first by ``python -m snake_rl.data.build
    out=DIR n_trajectories=N`` (plus ``build_overrides``) under a file lock, so that the runs of a
    sweep started together build it once.
    """
    from snake_rl.data import load_database
    from snake_rl.data.storage import is_database_dir

    if env_cfg.database:
        path = Path(str(env_cfg.database)).expanduser()
        if not is_database_dir(path):
            raise FileNotFoundError(f"env.database: {path} is not a database directory (build one with "
                                    f"python -m snake_rl.data.build out={path})")
        return load_database(path)
    path = default_database_dir(env_cfg)
    if not is_database_dir(path):
        if not build:
            raise FileNotFoundError(f"no cached database at {path}")
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path.parent / f".{path.name}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not is_database_dir(path):
                cmd = [sys.executable, "-m", "snake_rl.data.build", f"out={path}",
                       f"n_trajectories={int(env_cfg.build_n_trajectories)}", *_build_overrides(env_cfg)]
                subprocess.run(cmd, check=True)
    return load_database(path)


def split_rows(env_cfg, n_trajectories: int) -> tuple[list[int], list[int]]:
    """``(train rows, held-out rows)`` of ``env_cfg``: ``train_trajectories`` / ``heldout_trajectories``,
    each ``None`` meaning "every row not in the other" (both ``None``: train on all, hold out none)."""
    train_cfg, held_cfg = env_cfg.train_trajectories, env_cfg.heldout_trajectories
    if train_cfg is None:
        return split_trajectories(n_trajectories, held_cfg or ())
    train, _ = split_trajectories(n_trajectories, ())
    rows = sorted({_row(i, n_trajectories, "train_trajectories") for i in train_cfg})
    if not rows:
        raise ValueError("env.train_trajectories must not be empty")
    if held_cfg is None:
        held = [i for i in range(n_trajectories) if i not in rows]
    else:
        held = sorted({_row(i, n_trajectories, "heldout_trajectories") for i in held_cfg})
    if set(rows) & set(held):
        raise ValueError(f"env.train_trajectories {rows} and env.heldout_trajectories {held} overlap")
    return rows, held


def _row(i, n: int, name: str) -> int:
    i = int(i)
    if not -n <= i < n:
        raise ValueError(f"env.{name}: index {i} out of range [-{n}, {n - 1}] ({n} trajectories)")
    return i % n


def make_dataset_env(env_cfg, batch_size: int, device="cpu", seed: Optional[int] = None, split: str = "train",
                     database=None) -> DatasetTrackingEnv:
    """The :class:`DatasetTrackingEnv` of a ``dataset_tracking`` env config (the training factory).

    ``split``: ``"train"`` or ``"heldout"`` rows; ``database``: an already loaded database.
    """
    db = resolve_database(env_cfg) if database is None else database
    train, held = split_rows(env_cfg, db.n_trajectories)
    rows = {"train": train, "heldout": held}[split]
    if not rows:
        raise ValueError(f"env config selects no {split} trajectory")
    reach = db.meta.get("reach") if hasattr(db, "meta") else None
    return DatasetTrackingEnv(
        db.samples, trajectories=rows, samples_per_episode=int(env_cfg.samples_per_episode), start=env_cfg.start,
        num_envs=int(batch_size), workspace=env_cfg.workspace, workspace_margin=float(env_cfg.workspace_margin),
        reach=reach, dtype=_DTYPES[env_cfg.dtype], device=device, seed=seed,
    )


_DTYPES = {"float32": torch.float32, "float64": torch.float64}


def validate_env_config(env_cfg) -> None:
    """Range checks of a ``dataset_tracking`` env config (raises ``ConfigError`` naming the field)."""
    from snake_rl.config import ConfigError

    def need(ok, key, allowed):
        if not ok:
            raise ConfigError(f"config field env.{key} must be {allowed}, got {env_cfg[key]!r}")

    need(isinstance(env_cfg.samples_per_episode, int) and env_cfg.samples_per_episode >= 1, "samples_per_episode", "an integer >= 1")
    need(isinstance(env_cfg.build_n_trajectories, int) and env_cfg.build_n_trajectories >= 1, "build_n_trajectories", "an integer >= 1")
    need(env_cfg.start in START_MODES, "start", f"one of {START_MODES}")
    need(env_cfg.workspace in WORKSPACE_MODES, "workspace", f"one of {WORKSPACE_MODES}")
    need(env_cfg.workspace_margin >= 0, "workspace_margin", "a float >= 0")
    need(env_cfg.eval_rows_plot >= 0, "eval_rows_plot", "an integer >= 0")
    need(env_cfg.dtype in _DTYPES, "dtype", f"one of {tuple(_DTYPES)}")


_LOADED: Dict[str, Any] = {}


def cached_database(env_cfg):
    """:func:`resolve_database`, loaded once per process and path (evaluations reuse it)."""
    key = str(env_cfg.database or default_database_dir(env_cfg))
    if key not in _LOADED:
        _LOADED[key] = resolve_database(env_cfg)
    return _LOADED[key]


def offline_transitions(cfg, device="cpu"):
    """The database's transitions on the train rows, re-sliced into ``env.samples_per_episode``
    episodes (``agent=td3bc train.offline=true``); actions are the set-points the PID was given."""
    from snake_rl.data import transitions_view

    db = cached_database(cfg.env)
    train, _ = split_rows(cfg.env, db.n_trajectories)
    td = transitions_view(db, samples_per_episode=int(cfg.env.samples_per_episode))
    per = db.n_samples - 1
    idx = torch.cat([torch.arange(r * per, (r + 1) * per) for r in train])
    dtype = _DTYPES[cfg.env.dtype]
    return td[idx].to(device).apply(lambda x: x.to(dtype) if x.is_floating_point() else x)


def _factory(env_cfg, batch_size: int, device, seed):
    return make_dataset_env(env_cfg, batch_size, device, seed, database=cached_database(env_cfg))


def register() -> None:
    """Register the kind with the config schema, the training env factory, evaluator and offline data."""
    from snake_rl.config import register_env_schema, register_env_validator
    from snake_rl.training.envs import register_env, register_offline_data
    from snake_rl.training.evaluation import register_evaluator
    from snake_rl.evaluation.dataset import dataset_evaluator

    register_env_schema(KIND, DatasetTrackingEnvConfig)
    register_env_validator(KIND, validate_env_config)
    register_env(KIND, _factory, lambda env_cfg: int(env_cfg.samples_per_episode))
    register_offline_data(KIND, offline_transitions)
    register_evaluator(KIND, dataset_evaluator, score=("mean_error", False))


register()
