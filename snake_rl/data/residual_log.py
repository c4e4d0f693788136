"""The residual log: the online residual corrector's MDP recorded at every sample under an excitation policy.

:func:`build_residual_log` runs :class:`~snake_rl.envs.closed_loop_tracking.ClosedLoopTrackingEnv`
(the closed-loop env of ``+experiment=closed_loop_online``: the database's classical controller
drives the database's robot, one row per trajectory) with the excitation policy of
:mod:`snake_rl.data.residual_config` choosing each set-point offset, for ``budget_minutes`` of robot
time, and writes every transition through the databases' atomic writer
(:func:`~snake_rl.data.storage.write_tree`: sha256 of every array in ``database.json``, written last,
the directory renamed into place). :func:`load_residual_log` reads it back with the same checks as
:func:`~snake_rl.data.loading.load_database` (:func:`~snake_rl.data.loading.open_arrays`).

Layout (``arrays/transitions/...``, batch ``(N,)``, episode-major: the ``samples_per_episode``
transitions of episode 0 first), in the online corrector's keys, so TorchRL's losses read a batch:

| key | shape | value |
| --- | --- | --- |
| ``observation`` | (9 + 3 L,) | :func:`~snake_rl.envs.closed_loop_tracking.residual_observation`: the desired tip, the path ahead, the measured error, the previous offset |
| ``action`` | (3,) | the offset applied / ``offset_bound`` (in ``[-1, 1]``, the env's action) |
| ``behaviour_action`` | (3,) | the behaviour policy's part of it (``mix``; zero for ``ar1`` / ``prbs``) |
| ``("next", "observation")`` | (9 + 3 L,) | the observation at the next sample |
| ``("next", "reward")`` | (1,) | ``-|x_meas - x_des|`` (``reward: x_tip``: the true tip) at the next sample, m |
| ``("next", "error")``, ``("next", "tip_error")`` | (1,) | the next measured and true tip errors, m |
| ``("next", "done" | "truncated")`` | (1,) bool | True at an episode's last transition; ``terminated`` False |
| ``t`` | () | the time along the trajectory of the transition's first sample, s |
| ``trajectory_id``, ``episode_id``, ``sample_index`` | () int64 | the pool's trajectory, the episode, the step in it |
"""

from __future__ import annotations

import fcntl
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Optional

import torch
from tensordict import TensorDict, TensorDictBase
from tqdm.auto import tqdm

from snake_rl.checks import need
from snake_rl.data import residual_config as rc
from snake_rl.data.builder import make_arm, make_controller, make_plant
from snake_rl.data.cache import cache_root
from snake_rl.data.importing import has_robot_model
from snake_rl.data.loading import check_required, load_database, open_arrays, open_metadata
from snake_rl.data.storage import _DTYPES, DatabaseError, _check_target, is_database_dir, write_tree
from snake_rl.dtypes import FLOAT_DTYPE_NAMES, float_dtype
from snake_rl.envs.closed_loop_tracking import ClosedLoopTrackingEnv, observation_dim
from snake_rl.errors import ConfigError
from snake_rl.trajectories.sets import TrajectorySetConfig, make_trajectory_set

VECTOR_KEYS = ("action", "behaviour_action")
NEXT_SCALARS = ("reward", "error", "tip_error")
NEXT_FLAGS = ("done", "truncated", "terminated")
INDEX_KEYS = ("trajectory_id", "episode_id", "sample_index")


@dataclass
class ResidualLog:
    """A loaded residual log: the memory-mapped ``transitions`` and the metadata."""

    path: Path
    transitions: TensorDictBase
    meta: dict

    @property
    def config(self) -> dict:
        return dict(self.meta["config"])


def layout(n: int, obs_dim: int, dtype: torch.dtype) -> dict:
    """``{"transitions/<key>": (shape, dtype)}`` of a log of ``n`` transitions."""
    out = {"transitions/observation": ((n, obs_dim), dtype), "transitions/next/observation": ((n, obs_dim), dtype)}
    out.update({f"transitions/{k}": ((n, 3), dtype) for k in VECTOR_KEYS})
    out.update({f"transitions/next/{k}": ((n, 1), dtype) for k in NEXT_SCALARS})
    out.update({f"transitions/next/{k}": ((n, 1), torch.bool) for k in NEXT_FLAGS})
    out["transitions/t"] = ((n,), dtype)
    out.update({f"transitions/{k}": ((n,), torch.int64) for k in INDEX_KEYS})
    return out


# ---------------------------------------------------------------------------- excitation
class Excitation:
    """The excitation policy of a (checked) log config on a batch of ``B`` rows: :meth:`__call__`
    maps an observation batch to ``(action, behaviour_action)`` in units of ``offset_bound``."""

    def __init__(self, cfg: Mapping, B: int, generator: torch.Generator) -> None:
        ex = cfg["excitation"]
        self.kind, self.noise_kind = ex["kind"], ex["noise"] if ex["kind"] == "mix" else ex["kind"]
        self.amp, self.rho, self.period = float(ex["amplitude"]), float(ex["correlation"]), int(ex["period"])
        self.ki, self.dt = float(ex["behaviour_ki"]), float(cfg["sample_dt"])
        self.bound, self.scale = float(cfg["offset_bound"]), float(cfg["feature_scale"])
        L = len(cfg["lookahead"])
        self.err = slice(3 + 3 * L, 6 + 3 * L)
        self.B, self.gen = B, generator
        self.reset()

    def reset(self) -> None:
        self.k = 0
        self.noise = torch.zeros(self.B, 3, dtype=torch.float64)
        self.behaviour = torch.zeros(self.B, 3, dtype=torch.float64)

    def _noise(self) -> torch.Tensor:
        if self.noise_kind == "ar1":
            w = torch.randn(self.B, 3, generator=self.gen, dtype=torch.float64)
            if self.k == 0:
                self.noise = self.amp * w
            else:
                self.noise = self.rho * self.noise + math.sqrt(1.0 - self.rho**2) * self.amp * w
        elif self.k % self.period == 0:  # prbs: a fresh random sign per coordinate on its clock
            sign = torch.randint(2, (self.B, 3), generator=self.gen).to(torch.float64) * 2.0 - 1.0
            self.noise = self.amp * sign
        return self.noise

    def __call__(self, observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        noise = self._noise()
        if self.kind == "mix":  # the integrator on the measured error, held within the bound
            err = observation[..., self.err].to(torch.float64) * self.scale  # x_meas - x_des, m
            self.behaviour = (self.behaviour - self.ki * self.dt * err).clamp(-self.bound, self.bound)
        self.k += 1
        offset = (self.behaviour + noise).clamp(-self.bound, self.bound)
        return offset / self.bound, self.behaviour / self.bound


# ---------------------------------------------------------------------------- the build
def training_pool(build: Mapping, n_trajectories: int, trajectory_seed: int) -> list:
    """The generated training pool of the closed-loop env (``env.trajectories: generated``): the
    build's trajectory generators drawn with ``trajectory_seed``; never the held-out set."""
    trs, _, _ = make_trajectory_set(
        int(n_trajectories),
        make_arm(build).params.reach,
        float(build["duration"]),
        int(trajectory_seed),
        TrajectorySetConfig.from_dict(build.get("trajectories")),
    )
    return trs


def n_rows(log: ResidualLog) -> int:
    """The rows (trajectories, ``trajectory_id`` in ``[0, n)``) a log's transitions may lie on: its
    ``row_names`` when it has them (an imported log: one per run), else its generated training pool
    (:func:`training_pool`, the circle included when the build's generators include it)."""
    if "row_names" in log.meta:
        return len(log.meta["row_names"])
    cfg = log.config
    return len(training_pool(log.meta["database_config"], cfg["n_trajectories"], cfg["trajectory_seed"]))


def make_env(build: Mapping, cfg: Mapping, batch: int, seed: int) -> ClosedLoopTrackingEnv:
    """The closed-loop env of the log config ``cfg`` on the robot and controller of the build config ``build``."""
    dyn = make_arm(build)
    return ClosedLoopTrackingEnv(
        dyn,
        lambda n: make_plant(dict(build)),
        lambda m: make_controller(build["controller"], m, build["control_dt"], build.get("controller_params"))[0],
        training_pool(build, cfg["n_trajectories"], cfg["trajectory_seed"]),
        float(build["duration"]),
        control_dt=float(build["control_dt"]),
        sample_dt=float(cfg["sample_dt"]),
        samples_per_episode=int(cfg["samples_per_episode"]),
        lookahead=list(cfg["lookahead"]),
        offset_bound=float(cfg["offset_bound"]),
        action="offset",
        feature_scale=float(cfg["feature_scale"]),
        reward=str(cfg["reward"]),
        start=str(cfg["start"]),
        num_envs=int(batch),
        dtype=torch.float64,
        seed=int(seed),
        backend=str(build.get("backend", "auto")),
    )


def record(cfg: Mapping, build: Mapping) -> tuple[TensorDict, dict]:
    """Simulate the log of the (checked) config ``cfg`` on the robot of ``build``: ``(transitions, info)``."""
    n_ep = rc.n_episodes(cfg)
    B = min(int(cfg["num_envs"]), n_ep)
    T = int(cfg["samples_per_episode"])
    batches = math.ceil(n_ep / B)
    gen = torch.Generator().manual_seed(int(cfg["seed"]) + 1)
    env = make_env(build, cfg, B, int(cfg["seed"]))
    ex = Excitation(cfg, B, gen)
    parts = []
    tic = time.perf_counter()
    bar = tqdm(total=n_ep * T, disable=not cfg.get("progress", True), desc="residual log", unit="step")
    for b in range(batches):
        td = env.reset()
        ex.reset()
        t0, traj = env._t0.clone(), env._traj.clone()
        steps = []
        for k in range(T):
            a, beh = ex(td.get("observation"))
            td.set("action", a.to(td.get("observation").dtype))
            out = env.step(td)
            step = out.select("observation", "action").clone()
            step.set("behaviour_action", beh)
            nxt = out.get("next")
            step.set("next", nxt.select("observation", "reward", "error", "tip_error", *NEXT_FLAGS).clone())
            step.set("t", t0 + k * float(cfg["sample_dt"]))
            step.set("trajectory_id", traj)
            step.set("episode_id", torch.arange(B) + b * B)
            step.set("sample_index", torch.full((B,), k, dtype=torch.int64))
            steps.append(step)
            td = nxt.exclude("reward", *NEXT_FLAGS)
            bar.update(min(B, n_ep - b * B))
        parts.append(torch.stack(steps, 1)[: min(B, n_ep - b * B)])  # (rows, T): episode-major
    bar.close()
    data = torch.cat(parts, 0).reshape(-1)
    dtype = float_dtype(cfg["dtype"])
    data = data.apply(lambda x: x.to(dtype) if x.is_floating_point() else x)
    off = data.get("action").to(torch.float64) * float(cfg["offset_bound"])
    beh = data.get("behaviour_action").to(torch.float64) * float(cfg["offset_bound"])
    exc = off - beh
    info = {
        "n_episodes": n_ep,
        "batches": batches,
        "rows_per_batch": B,
        "simulate_s": time.perf_counter() - tic,
        "applied_offset": {
            "rms_m": float(off.pow(2).mean().sqrt()),
            "max_abs_m": float(off.abs().max()),
            "at_bound_share": float((off.abs() >= float(cfg["offset_bound"]) * (1 - 1e-9)).to(torch.float64).mean()),
        },
        "excitation_part": {"rms_m": float(exc.pow(2).mean().sqrt()), "max_abs_m": float(exc.abs().max())},
        "mean_measured_error_m": float(data.get(("next", "error")).to(torch.float64).mean()),
        "mean_tip_error_m": float(data.get(("next", "tip_error")).to(torch.float64).mean()),
    }
    return data, info


def build_residual_log(cfg: Optional[Mapping] = None, *, prefix: str = "log") -> Path:
    """Check ``cfg`` (:func:`~snake_rl.data.residual_config.log_config`), simulate and write the log
    to ``cfg["out"]``; returns its path. The database ``cfg["database"]`` gives the robot and controller."""
    c = rc.log_config(cfg, prefix)
    for key in ("database", "out"):
        need(c[key] not in (None, ""), f"{prefix}.{key}", "set: a directory", c[key])
    out = Path(c["out"]).absolute()
    try:
        _check_target(out, bool(c["overwrite"]))  # before minutes of simulation
    except FileExistsError as exc:
        raise ConfigError(f"config field {prefix}.out: {exc}") from exc
    db = load_database(c["database"])
    build = db.meta["config"]
    every = float(c["sample_dt"]) / float(build["control_dt"])
    need(
        every >= 1 and abs(every - round(every)) < 1e-6 * every,
        f"{prefix}.sample_dt",
        f"a positive multiple of the database's control_dt ({build['control_dt']} s)",
        c["sample_dt"],
    )
    n_max = int(round(float(build["duration"]) / float(c["sample_dt"]))) - max(c["lookahead"])
    need(
        c["samples_per_episode"] <= n_max,
        f"{prefix}.samples_per_episode",
        f"an integer in [1, {n_max}] (the database's {build['duration']:g} s trajectories less the largest lookahead)",
        c["samples_per_episode"],
    )
    data, info = record(c, build)
    L = len(c["lookahead"])
    ex = c["excitation"]
    episode_s = c["samples_per_episode"] * c["sample_dt"]
    meta = {
        "format": rc.FORMAT,
        "format_version": rc.FORMAT_VERSION,
        "n_transitions": int(data.shape[0]),
        "n_episodes": info["n_episodes"],
        "observation_dim": observation_dim(L),
        "dtype": c["dtype"],
        "sample_dt": float(c["sample_dt"]),
        "samples_per_episode": int(c["samples_per_episode"]),
        "robot_time_s": info["n_episodes"] * episode_s,
        "budget_minutes": float(c["budget_minutes"]),
        "excitation": {
            "kind": ex["kind"],
            "amplitude_m": float(ex["amplitude"]),
            "amplitude_is": "std per coordinate (ar1)"
            if (ex["noise"] if ex["kind"] == "mix" else ex["kind"]) == "ar1"
            else "level per coordinate (prbs)",
            "offset_bound_m": float(c["offset_bound"]),
            **(
                {"behaviour": ex["behaviour"], "behaviour_ki": float(ex["behaviour_ki"])} if ex["kind"] == "mix" else {}
            ),
            "measured": {k: info[k] for k in ("applied_offset", "excitation_part")},
        },
        "database": {
            "path": str(Path(c["database"]).absolute()),
            "created": db.meta.get("created"),
            "plant": build.get("plant", {}),
            "plant_seed": build.get("plant_seed", 0),
            "controller": build.get("controller"),
        },
        "database_config": build,
        "config": {k: v for k, v in c.items() if k not in ("out", "overwrite", "progress")},
        "extra": {"build": info},
    }
    return write_tree(TensorDict({"transitions": data}, batch_size=[]), out, meta, bool(c["overwrite"]))


# ---------------------------------------------------------------------------- loading
_REQUIRED = {
    "format": str,
    "format_version": int,
    "n_transitions": int,
    "n_episodes": int,
    "observation_dim": int,
    "dtype": str,
    "sample_dt": float,
    "samples_per_episode": int,
    "robot_time_s": float,
    "excitation": dict,
    "database_config": dict,
    "config": dict,
    "arrays": dict,
}


def read_log_metadata(path: str | os.PathLike) -> dict:
    """Parse and check a residual log's ``database.json`` (fields, types, format, sizes)."""
    meta, meta_path = open_metadata(path, "residual log")
    if meta.get("format") != rc.FORMAT:
        hint = " (a trajectory database: a residual log is built with python -m snake_rl.data.build_residual)"
        raise DatabaseError(
            f"format is {meta.get('format')!r}, expected {rc.FORMAT!r}" + hint,
            check="metadata",
            key="format",
            path=meta_path,
        )
    check_required(meta, _REQUIRED, meta_path)
    if meta["format_version"] != rc.FORMAT_VERSION:
        raise DatabaseError(
            f"format_version {meta['format_version']} is not supported (this code reads {rc.FORMAT_VERSION})",
            check="metadata",
            key="format_version",
            path=meta_path,
        )
    if meta["dtype"] not in FLOAT_DTYPE_NAMES:
        raise DatabaseError(
            f"dtype must be one of {FLOAT_DTYPE_NAMES}, got {meta['dtype']!r}",
            check="metadata",
            key="dtype",
            path=meta_path,
        )
    if meta["n_transitions"] != meta["n_episodes"] * meta["samples_per_episode"]:
        raise DatabaseError(
            f"inconsistent sizes: n_transitions {meta['n_transitions']} != n_episodes {meta['n_episodes']} x "
            f"samples_per_episode {meta['samples_per_episode']}",
            check="metadata",
            path=meta_path,
        )
    return meta


def load_residual_log(path: str | os.PathLike, *, verify_checksums: bool = True) -> ResidualLog:
    """Load and validate a residual log (the checks of :func:`~snake_rl.data.loading.load_database`:
    metadata, key set, shapes, dtypes, finite floats, sha256); raises :class:`DatabaseError`."""
    path = Path(path)
    meta = read_log_metadata(path)
    expected = layout(meta["n_transitions"], meta["observation_dim"], _DTYPES[meta["dtype"]])
    root = open_arrays(path, meta, expected, verify_checksums=verify_checksums)
    return ResidualLog(path=path, transitions=root.get("transitions"), meta=meta)


def log_dir(database: str | os.PathLike, cfg: Mapping) -> Path:
    """The cache directory of the log of ``cfg`` (a checked log config) on the database directory
    ``database``: ``$SNAKE_RL_CACHE/residual_log_<database name>_<hash>`` (:func:`~snake_rl.data.residual_config.log_hash`)."""
    return cache_root() / f"residual_log_{Path(database).name}_{rc.log_hash(cfg)}"


def ensure_residual_log(database: str | os.PathLike, cfg: Mapping, progress: bool = True) -> Path:
    """The cache directory of the log (:func:`log_dir`), built first in this process when missing,
    under the lock file ``.<name>.lock`` beside it (as :func:`~snake_rl.data.cache.ensure_database`)."""
    p = log_dir(database, cfg)
    if is_database_dir(p):
        return p
    p.parent.mkdir(parents=True, exist_ok=True)
    with open(p.parent / f".{p.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if is_database_dir(p):
            return p
        flat = {**_flat(cfg), "database": str(database), "out": str(p)}
        args = " ".join(
            f"{k}={v if isinstance(v, str) else json.dumps(v, separators=(',', ':'))}" for k, v in flat.items()
        )
        print(
            f"building the residual log {p} (python -m snake_rl.data.build_residual {args})",
            file=sys.stderr,
            flush=True,
        )
        t0 = time.perf_counter()
        build_residual_log(
            {**cfg, "database": str(database), "out": str(p), "progress": progress}, prefix="env.log_build"
        )
        print(f"wrote {p} in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    return p


def _flat(cfg: Mapping, prefix: str = "") -> dict:
    out = {}
    for k, v in cfg.items():
        if k in ("out", "overwrite", "progress"):
            continue
        if isinstance(v, Mapping):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def check_matches(log: ResidualLog, env_cfg: Any, database_config: Mapping, prefix: str = "env") -> None:
    """Refuse a log whose MDP differs from the env's (:data:`~snake_rl.data.residual_config.MDP_FIELDS`;
    an imported log, ``source: import``, has no :data:`~snake_rl.data.residual_config.POOL_FIELDS`)
    or whose robot and controller differ from the env database's, naming the field. A database with
    no robot model (imported from a robot's logs, :func:`~snake_rl.data.importing.has_robot_model`)
    names its robot by the arm and the controller of its mapping only: those two must match."""
    cfg = log.config
    imported = log.meta.get("source") == "import"
    for key in rc.MDP_FIELDS:
        if imported and key in rc.POOL_FIELDS:
            continue  # how the simulator draws its episodes: an imported log's are the robot's runs
        want = env_cfg[key] if isinstance(env_cfg, Mapping) else getattr(env_cfg, key)
        want = list(want) if key == "lookahead" else want
        got = cfg.get(key)
        same = [int(x) for x in got] == [int(x) for x in want] if key == "lookahead" else got == want
        if isinstance(got, float) or isinstance(want, float):
            same = abs(float(got) - float(want)) <= 1e-12 * max(1.0, abs(float(want)))
        need(same, f"{prefix}.{key}", f"the residual log's {key} ({got!r}, {log.path})", want)
    robot = ("plant", "plant_seed", "controller", "controller_params", "control_dt", "arm", "duration")
    if not has_robot_model({"config": database_config}):
        robot = ("controller", "arm")  # the rest (the logs' duration, ...) describe a simulator's runs
    for key in robot:
        need(
            log.meta["database_config"].get(key) == database_config.get(key),
            f"{prefix}.log",
            f"a log recorded on the env database's robot and controller (they differ in {key!r})",
            str(log.path),
        )


__all__ = [
    "ResidualLog",
    "Excitation",
    "layout",
    "training_pool",
    "n_rows",
    "make_env",
    "record",
    "build_residual_log",
    "read_log_metadata",
    "load_residual_log",
    "check_matches",
    "log_dir",
    "ensure_residual_log",
]
