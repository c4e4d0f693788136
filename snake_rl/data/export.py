"""Exports of a database for other offline-RL code: the D4RL flat layout and a Minari dataset.

D4RL (:func:`export_d4rl`, :func:`load_d4rl`): one array per key over all transitions, in the
database's (trajectory-major) order::

    observations (N, 3) | actions (N, 3) | next_observations (N, 3) | rewards (N,)
    terminals (N,) bool  = ("next", "terminated")   (all False: episodes end by time limit)
    timeouts (N,) bool   = ("next", "truncated")    (True on the last transition of an episode)
    infos/desired (N, 3) | infos/t (N,) | infos/trajectory_id, infos/episode_id, infos/sample_index (N,)

written as ``.npz`` (numpy) or, with h5py installed and a ``.hdf5`` / ``.h5`` suffix, as HDF5 with
the same dataset names.

Minari (:func:`export_minari`): one Minari episode per database episode, with ``n`` steps,
``n + 1`` observations (the measured tips of the episode's samples, the last one the final next
observation), ``n`` actions, rewards, terminations (False) and truncations (True at the end), and
``infos`` holding the desired tip and the time of each observation; the env spec is
``snake_rl/TipReplay-v0`` (a replay of the dataset itself).

Log table (:func:`export_table`): the samples as CSV / Parquet / HDF5 columns that
``python -m snake_rl.data.import`` reads back into the same database. The dataset lands under
``$MINARI_DATASETS_PATH`` (default ``~/.minari/datasets``); Minari stores it as HDF5 (needs h5py).
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from pathlib import Path
from typing import Optional

import gymnasium as gym
import numpy as np
import torch

from snake_rl.data.replay import transitions_view
from snake_rl.data.schema import episode_slices
from snake_rl.data.storage import TrajectoryDatabase
from snake_rl.envs.tip_replay import ENV_ID as REPLAY_ENV_ID

D4RL_KEYS = ("observations", "actions", "next_observations", "rewards", "terminals", "timeouts")
INFO_KEYS = ("desired", "t", "trajectory_id", "episode_id", "sample_index")
HDF5_SUFFIXES = (".hdf5", ".h5")
#: Default Minari dataset id: ``namespace/name-vVERSION``.
DEFAULT_MINARI_ID = "snake_rl/pid-database-v0"
#: Margin (m) added on each side of the data's extent for the Minari observation / action boxes.
DEFAULT_SPACE_MARGIN = 0.05


def d4rl_arrays(db: TrajectoryDatabase, *, samples_per_episode: Optional[int] = None, trajectories=None) -> dict:
    """The D4RL-layout numpy arrays of ``db`` (see the module docstring)."""
    td = transitions_view(db, samples_per_episode=samples_per_episode, trajectories=trajectories)

    def arr(key):
        return td.get(key).numpy()

    out = {
        "observations": arr("observation"),
        "actions": arr("action"),
        "next_observations": arr(("next", "observation")),
        "rewards": arr(("next", "reward")).reshape(-1),
        "terminals": arr(("next", "terminated")).reshape(-1),
        "timeouts": arr(("next", "truncated")).reshape(-1),
    }
    out["infos/desired"] = arr("desired")
    for key in INFO_KEYS[1:]:
        out[f"infos/{key}"] = arr(key)
    return out


def export_d4rl(
    db: TrajectoryDatabase, path: str | os.PathLike, *, samples_per_episode: Optional[int] = None, trajectories=None
) -> Path:
    """Write the D4RL layout to ``path`` (``.npz``, or ``.hdf5`` / ``.h5`` with h5py); returns the path."""
    path = Path(path)
    arrays = d4rl_arrays(db, samples_per_episode=samples_per_episode, trajectories=trajectories)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        if path.suffix in HDF5_SUFFIXES:
            try:
                import h5py
            except ImportError as exc:
                raise ImportError(f"writing {path.suffix} needs h5py; use a .npz path instead") from exc
            with h5py.File(tmp, "w") as f:
                for key, value in arrays.items():
                    f.create_dataset(key, data=value)
        elif path.suffix == ".npz":
            with open(tmp, "wb") as f:
                np.savez(f, **arrays)
        else:
            raise ValueError(f"D4RL export path must end in .npz, .hdf5 or .h5, got {path.name!r}")
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def load_d4rl(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a D4RL file written by :func:`export_d4rl` (or any file with the D4RL keys)."""
    path = Path(path)
    if path.suffix in HDF5_SUFFIXES:
        import h5py

        out = {}
        with h5py.File(path, "r") as f:
            f.visititems(lambda name, obj: out.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
    else:
        with np.load(path, allow_pickle=False) as f:  # object arrays would be unpickled: refused
            out = {k: f[k] for k in f.files}
    missing = [k for k in D4RL_KEYS if k not in out]
    if missing:
        raise ValueError(f"{path} is not a D4RL file: missing keys {missing}")
    return out


#: Suffixes :func:`export_table` writes: CSV, Parquet (pyarrow) and HDF5 (h5py).
TABLE_SUFFIXES = (".csv", ".parquet", ".pq", ".h5", ".hdf5")


def table_columns(db: TrajectoryDatabase) -> dict[str, np.ndarray]:
    """The samples as flat columns (one row per sample, trajectory-major), named as the import's
    default mapping reads them (``conf/import/default.yaml``): ``run``, ``name``, ``t``,
    ``x_des_x`` .. ``x_tip_z``, ``q_0`` .. ``q_{2N-1}``, ``qd_*``, ``q_ref_*``, ``torque_*``."""
    s = db.samples
    n, T = db.n_trajectories, db.n_samples
    names = db.trajectory_names
    out: dict[str, np.ndarray] = {
        "run": np.repeat(np.arange(n), T),
        "name": np.repeat(np.asarray(names, dtype=object), T),
        "t": s.get("t").numpy().reshape(-1),
    }
    for key in ("x_des", "x_meas", "x_set", "x_tip"):
        v = s.get(key).numpy().reshape(-1, 3)
        for j, axis in enumerate("xyz"):
            out[f"{key}_{axis}"] = v[:, j]
    for key in ("q", "qd", "q_ref", "torque"):
        v = s.get(key).numpy().reshape(n * T, -1)
        for j in range(v.shape[1]):
            out[f"{key}_{j}"] = v[:, j]
    return out


def export_table(db: TrajectoryDatabase, path: str | os.PathLike) -> Path:
    """Write the samples as a log table (:func:`table_columns`) to ``path``: ``.csv`` (floats with
    enough digits to read back the stored value exactly), ``.parquet`` / ``.pq`` (pyarrow) or
    ``.h5`` / ``.hdf5`` (h5py, one 1-d dataset per column); written atomically. The import
    (``python -m snake_rl.data.import``) reads it back into the same arrays."""
    digits = 9 if db.dtype == np.float32 or str(db.dtype).endswith("float32") else 17
    return write_columns(table_columns(db), path, digits)


def write_columns(cols: dict, path: str | os.PathLike, digits: int = 17) -> Path:
    """Write flat columns ``{name: (n,) array}`` as a log table to ``path`` (``.csv`` with floats of
    ``digits`` significant digits, ``.parquet`` / ``.pq`` or ``.h5`` / ``.hdf5``), atomically."""
    from snake_rl.atomic import replacing

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in TABLE_SUFFIXES:
        raise ValueError(f"table export path must end in one of {TABLE_SUFFIXES}, got {path.name!r}")
    with replacing(path) as tmp:
        if suffix == ".csv":
            import csv

            names = list(cols)
            text = {
                k: (v.astype(str) if v.dtype.kind in "iuO" else np.char.mod(f"%.{digits}g", v)) for k, v in cols.items()
            }
            with open(tmp, "w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow(names)
                w.writerows(zip(*(text[k] for k in names)))
        elif suffix in (".parquet", ".pq"):
            try:
                import pyarrow as pa
                import pyarrow.parquet as pq
            except ImportError as exc:
                raise ImportError("writing Parquet needs pyarrow: pip install 'snake_rl[import]'") from exc
            table = pa.table({k: (v.tolist() if v.dtype.kind == "O" else v) for k, v in cols.items()})
            pq.write_table(table, tmp)
        else:
            import h5py

            with h5py.File(tmp, "w") as f:
                for k, v in cols.items():
                    f.create_dataset(k, data=v.astype("S") if v.dtype.kind == "O" else v)
    return path


def residual_table_columns(log) -> dict[str, np.ndarray]:
    """A residual log (:class:`~snake_rl.data.residual_log.ResidualLog`) as flat columns, one run per
    episode (the simulator restarts the robot at each): ``run`` (the episode), ``trajectory`` (its
    row), ``t``, ``x_des_*``, ``x_meas_*``, ``offset_*``, ``behaviour_*``, ``tip_error`` and
    ``ahead_{h}_*`` at each of the episode's ``samples_per_episode + 1`` samples (the last one the
    final next observation; its offset, never applied in the log, repeats the previous one; the first
    sample's ``tip_error``, never part of a transition, is its measured error), named as the import's
    default mapping reads them (``conf/import/default.yaml``, section ``residual``)."""
    td, meta = log.transitions, log.meta
    cfg = log.config
    L, T, E = list(cfg["lookahead"]), int(meta["samples_per_episode"]), int(meta["n_episodes"])
    scale, bound, dt = float(cfg["feature_scale"]), float(cfg["offset_bound"]), float(meta["sample_dt"])

    def per_episode(key, width=None):
        v = td.get(key).to(torch.float64).numpy()
        return v.reshape(E, T, -1) if width is None else v.reshape(E, T, width)

    obs = np.concatenate([per_episode("observation"), per_episode(("next", "observation"))[:, -1:]], 1)
    x_des = obs[..., :3]
    ahead = x_des[..., None, :] + scale * obs[..., 3 : 3 + 3 * len(L)].reshape(E, T + 1, len(L), 3)
    x_meas = x_des + scale * obs[..., 3 + 3 * len(L) : 6 + 3 * len(L)]

    def held_last(v):  # (E, T, 3) -> (E, T + 1, 3), the last sample repeating the previous one
        return np.concatenate([v, v[:, -1:]], 1)

    offset = held_last(per_episode("action") * bound)
    behaviour = held_last(per_episode("behaviour_action") * bound)
    tip = np.concatenate(
        [np.linalg.norm(x_meas[:, :1] - x_des[:, :1], axis=-1), per_episode(("next", "tip_error"))[..., 0]], 1
    )
    t = per_episode("t")[..., 0]
    t = np.concatenate([t, t[:, -1:] + dt], 1)
    n = E * (T + 1)
    out: dict[str, np.ndarray] = {
        "run": np.repeat(td.get("episode_id").numpy().reshape(E, T)[:, 0], T + 1),
        "trajectory": np.repeat(td.get("trajectory_id").numpy().reshape(E, T)[:, 0], T + 1),
        "t": t.reshape(n),
    }
    for key, v in (("x_des", x_des), ("x_meas", x_meas), ("offset", offset), ("behaviour", behaviour)):
        for j, axis in enumerate("xyz"):
            out[f"{key}_{axis}"] = v[..., j].reshape(n)
    out["tip_error"] = tip.reshape(n)
    for i, h in enumerate(L):
        for j, axis in enumerate("xyz"):
            out[f"ahead_{h}_{axis}"] = ahead[:, :, i, j].reshape(n)
    return out


def residual_mapping(log) -> dict:
    """The import mapping (``--mapping``, over ``conf/import/default.yaml``) that reads
    :func:`export_residual_table`'s table back into ``log``: its arm, MDP and excitation."""
    cfg, ex = log.config, log.meta["excitation"]
    arm = log.meta["database_config"].get("arm") or {}
    desc = ex.get("description") or ", ".join(f"{k} {ex[k]}" for k in ("kind", "behaviour", "amplitude_is") if k in ex)
    return {
        "arm": {k: arm[k] for k in ("n_links", "link_length", "link_mass") if k in arm},
        "dtype": log.meta["dtype"],
        "residual": {
            "lookahead": [int(h) for h in cfg["lookahead"]],
            "feature_scale": float(cfg["feature_scale"]),
            "offset_bound": float(cfg["offset_bound"]),
            "samples_per_episode": int(log.meta["samples_per_episode"]),
            "reward": str(cfg["reward"]),
            "excitation": desc,
            "excitation_amplitude": ex.get("amplitude_m"),
        },
    }


def export_residual_table(log_path: str | os.PathLike, path: str | os.PathLike) -> Path:
    """Write the residual log at ``log_path`` as a log table (:func:`residual_table_columns`; CSV
    with 17 significant digits, Parquet or HDF5) that ``python -m snake_rl.data.import --residual``
    (with :func:`residual_mapping`) reads back into the same arrays."""
    from snake_rl.data.residual_log import load_residual_log

    return write_columns(residual_table_columns(load_residual_log(log_path)), path, 17)


def _box(low: np.ndarray, high: np.ndarray, dtype):
    import gymnasium as gym

    return gym.spaces.Box(low=low.astype(dtype), high=high.astype(dtype), shape=(3,), dtype=dtype)


def export_minari(
    db: TrajectoryDatabase,
    dataset_id: str = DEFAULT_MINARI_ID,
    *,
    samples_per_episode: Optional[int] = None,
    trajectories=None,
    space_margin: float = DEFAULT_SPACE_MARGIN,
    author: str = "snake_rl",
    author_email: Optional[str] = None,
    code_permalink: Optional[str] = None,
    description: Optional[str] = None,
):
    """Create the Minari dataset ``dataset_id`` from ``db``; returns the :class:`minari.MinariDataset`.

    Args:
        db: a loaded database.
        dataset_id: Minari id ``(namespace/)name(-vN)``; it must not exist yet.
        samples_per_episode: transitions per Minari episode (default: the database's).
        trajectories: a contiguous range of trajectories (see :func:`transitions_view`).
        space_margin: metres around the extent of the data for the observation / action ``Box``es (>= 0).
        author, author_email, code_permalink, description: Minari metadata.

    The dataset's env spec is ``snake_rl/TipReplay-v0`` (:mod:`snake_rl.envs.tip_replay`) with this
    dataset's id and boxes, so ``minari.load_dataset(dataset_id).recover_environment()`` and d3rlpy's
    ``get_minari`` open it; Minari's warning about a missing ``eval_env`` is silenced here (the
    replay is its own evaluation env). ``infos`` hold ``desired`` and ``t`` (s) per observation.
    """
    import minari
    from minari.data_collector import EpisodeBuffer

    if not space_margin >= 0:
        raise ValueError(f"space_margin must be >= 0, got {space_margin!r}")
    td = transitions_view(db, samples_per_episode=samples_per_episode, trajectories=trajectories)
    spe = db.samples_per_episode if samples_per_episode is None else samples_per_episode
    first_traj = int(td.get("trajectory_id")[0])
    n_traj = td.shape[0] // (db.n_samples - 1)
    obs, nxt = td.get("observation").numpy(), td.get(("next", "observation")).numpy()
    act, des = td.get("action").numpy(), td.get("desired").numpy()
    rew = td.get(("next", "reward")).numpy().reshape(-1)
    term = td.get(("next", "terminated")).numpy().reshape(-1)
    trunc = td.get(("next", "truncated")).numpy().reshape(-1)
    per = db.n_samples - 1
    buffers = []
    for i, (traj, start, stop) in enumerate(episode_slices(n_traj, db.n_samples, spe)):
        a, b = traj * per + start, traj * per + stop
        observations = np.concatenate([obs[a:b], nxt[b - 1 : b]], 0)
        desired_next = db.samples.get("x_des")[first_traj + traj, stop].numpy()[None]
        buffers.append(
            EpisodeBuffer(
                id=i,
                observations=observations,
                actions=act[a:b],
                rewards=rew[a:b],
                terminations=term[a:b],
                truncations=trunc[a:b],
                infos={
                    "desired": np.concatenate([des[a:b], desired_next], 0),
                    "t": db.samples.get("t")[first_traj + traj, start : stop + 1].numpy(),
                },
            )
        )
    pts = np.concatenate([obs, nxt, act, des], 0)
    low, high = pts.min(0) - space_margin, pts.max(0) + space_margin
    spec = dataclasses.replace(
        gym.spec(REPLAY_ENV_ID),
        kwargs={
            "dataset_id": dataset_id,
            "low": low.astype(np.float32).tolist(),
            "high": high.astype(np.float32).tolist(),
        },
        max_episode_steps=max(
            len(b.actions) for b in buffers
        ),  # d3rlpy's get_minari wraps the env in a TimeLimit of it
    )
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"`eval_env` is set to None")
        return minari.create_dataset_from_buffers(
            dataset_id=dataset_id,
            buffer=buffers,
            env=spec,
            observation_space=_box(low, high, obs.dtype),
            action_space=_box(low, high, obs.dtype),
            algorithm_name=str(db.meta.get("config", {}).get("controller", "unknown")),
            author=author,
            author_email=author_email,
            code_permalink=code_permalink,
            description=description
            or (
                f"snake_rl PID trajectory database {db.path.name}: {db.n_trajectories} trajectories x {db.n_samples} "
                f"samples every {db.sample_dt} s; observation = measured tip, action = set-point, reward = -|action - desired|"
            ),
            data_format="hdf5",
        )


__all__ = [
    "D4RL_KEYS",
    "d4rl_arrays",
    "export_d4rl",
    "load_d4rl",
    "export_minari",
    "export_table",
    "table_columns",
    "DEFAULT_MINARI_ID",
]
