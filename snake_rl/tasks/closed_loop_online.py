"""``env.corrector.mode=online``: residual RL in closed loop on the database's robot (the paper's "continuous learning").

The data-driven task (:mod:`snake_rl.tasks.dataset_tracking`) hands its env, evaluation, baseline
and closed-loop evaluation to this module when ``env.corrector.mode`` is ``online``:

* env: :class:`~snake_rl.envs.closed_loop_tracking.ClosedLoopTrackingEnv` running the database's
  controller (``controller``, ``controller_params``, ``control_dt`` of its build, on the nominal
  arm) on the database's robot (``plant`` + ``plant_seed``: :func:`snake_rl.data.build.make_plant`),
  one row per trajectory, each env step one ``online.sample_dt``; the trajectories are drawn
  (seeded) from the build's generators with ``online.trajectory_seed`` (``online.trajectories:
  generated``) or are the database's train rows (``database``), never the held-out set;
* evaluation during training (:func:`evaluate_online`): greedy episodes on ``online.eval_envs``
  rows from a fixed seed, the true tip error against the same episodes with a zero offset (the
  database's controller alone);
* closed-loop evaluation (``python -m snake_rl.evaluation RUN_DIR``): :data:`ONLINE_METHODS` in one
  batched closed loop (:func:`snake_rl.tasks.dataset_closed_loop.run_methods`), the integrator's
  gain tuned on training trajectories (:func:`tune_integrator`) unless ``--integrator-ki`` is given.

No warm start from an offline corrector: the offline correctors read the measured tip (and the
desired velocity) and output a position or an offset from it, this one reads the desired path
ahead, the tracking error and its previous offset; the networks' inputs differ in size and meaning.
"""

from __future__ import annotations

import time

import torch

from snake_rl.checks import need
from snake_rl.data.build import make_arm
from snake_rl.envs.closed_loop_tracking import ClosedLoopTrackingEnv
from snake_rl.evaluation.closed_loop import compare_methods, integral_setpoint, online_setpoint
from snake_rl.evaluation.rollouts import greedy_rollout
from snake_rl.tasks.dataset_closed_loop import controller_factory, robot_factory
from snake_rl.tasks.spec import (
    DEFAULT_ONLINE_METHODS,
    ONLINE_METHODS,
    TRAJECTORY_SOURCES,
    OnlineConfig,
    validate_online,
)
from snake_rl.trajectories.sets import TrajectorySetConfig, make_trajectory_set

#: The integrator's gain grid (1/s) and its tuning runs: the first trajectories of the training
#: pool, from t = 0, on the database's robot (training data only).
INTEGRATOR_GRID = (0.5, 1.0, 2.0, 4.0, 8.0)
INTEGRATOR_TUNE_TRAJECTORIES = 4
INTEGRATOR_TUNE_DURATION = 40.0


def online_config(corrector) -> OnlineConfig:
    """``corrector.online`` as an :class:`OnlineConfig` (defaults for a run saved before it existed)."""
    c = corrector.get("online") if hasattr(corrector, "get") else getattr(corrector, "online", None)
    if isinstance(c, OnlineConfig):
        return c
    return OnlineConfig(**{**OnlineConfig().__dict__, **dict(c or {})})


def generated_trajectories(db, online: OnlineConfig) -> list:
    """The generated training pool: the build's trajectory generators drawn with ``trajectory_seed``."""
    build = db.meta["config"]
    trs, _, _ = make_trajectory_set(
        int(online.n_trajectories),
        make_arm(build).params.reach,
        float(build["duration"]),
        int(online.trajectory_seed),
        TrajectorySetConfig.from_dict(build.get("trajectories")),
    )
    return trs


def make_online_env(
    db,
    pool: list,
    online: OnlineConfig,
    offset_bound: float,
    samples_per_episode: int,
    batch_size: int,
    dtype: torch.dtype = torch.float32,
    device="cpu",
    seed=None,
    plant_seed=None,
) -> ClosedLoopTrackingEnv:
    """The online env on the database's robot and controller (errors name the config fields)."""
    build = db.meta["config"]
    duration = float(build["duration"])
    every = float(online.sample_dt) / float(build["control_dt"])
    need(
        every >= 1 and abs(every - round(every)) < 1e-6 * every,
        "env.corrector.online.sample_dt",
        f"a positive multiple of the database's control_dt ({build['control_dt']} s)",
        online.sample_dt,
    )
    n_max = int(round(duration / float(online.sample_dt))) - max(online.lookahead)
    need(
        int(samples_per_episode) <= n_max,
        "env.samples_per_episode",
        f"an integer in [1, {n_max}] with corrector.mode=online (the {duration:g} s trajectories in "
        f"{online.sample_dt} s samples, less the largest lookahead)",
        samples_per_episode,
    )
    return ClosedLoopTrackingEnv(
        make_arm(build),
        robot_factory(build, plant_seed),
        controller_factory(build),
        pool,
        duration,
        control_dt=float(build["control_dt"]),
        sample_dt=float(online.sample_dt),
        samples_per_episode=int(samples_per_episode),
        lookahead=list(online.lookahead),
        offset_bound=float(offset_bound),
        action=online.action,
        increment_bound=float(online.increment_bound),
        feature_scale=float(online.feature_scale),
        reward=online.reward,
        start=online.start,
        num_envs=int(batch_size),
        dtype=dtype,
        device=torch.device(device),
        seed=seed,
        backend=str(build.get("backend", "auto")),
    )


def zero_policy(td):
    """The database's controller alone: a zero offset."""
    return td.set("action", torch.zeros(*td.batch_size, 3, dtype=td.get("observation").dtype, device=td.device))


def episode_errors(env: ClosedLoopTrackingEnv, policy, steps: int) -> dict[str, float]:
    """Mean true and measured tip error over one greedy episode of every row of ``env``."""
    td = greedy_rollout(env, policy, steps)
    nxt = td.get("next")
    return {"tip": float(nxt.get("tip_error").mean()), "measured": float(nxt.get("error").mean())}


_PID_CACHE: dict = {}


def pid_errors(make_env, steps: int, key) -> dict[str, float]:
    """:func:`episode_errors` of the zero offset in ``make_env()``, computed once per ``key`` in a process."""
    if key not in _PID_CACHE:
        _PID_CACHE[key] = episode_errors(make_env(), zero_policy, steps)
    return _PID_CACHE[key]


def evaluate_online(actor, make_env, steps: int, key) -> dict[str, float]:
    """Greedy episodes of ``actor`` in ``make_env()`` (a fixed seed) and of the zero offset on the
    same episodes (:func:`pid_errors`): ``mean_error`` (true tip, m), ``measured_error``,
    ``pid_mean_error``, ``pid_measured_error``, ``ratio`` (mean_error / pid_mean_error)."""
    pid = pid_errors(make_env, steps, key)
    got = episode_errors(make_env(), actor, steps)
    return {
        "mean_error": got["tip"],
        "measured_error": got["measured"],
        "pid_mean_error": pid["tip"],
        "pid_measured_error": pid["measured"],
        "ratio": got["tip"] / pid["tip"] if pid["tip"] > 0 else float("nan"),
    }


def tune_integrator(db, pool: list, online: OnlineConfig, offset_bound: float, grid=INTEGRATOR_GRID) -> dict:
    """The integrator's gain from ``grid`` with the least mean true tip error on the first
    :data:`INTEGRATOR_TUNE_TRAJECTORIES` training trajectories, :data:`INTEGRATOR_TUNE_DURATION` s
    each, on the database's robot. Returns ``{"ki", "errors": {ki: m}, "pid": m, "cpu_s"}``."""
    build = db.meta["config"]
    trs = pool[:INTEGRATOR_TUNE_TRAJECTORIES]
    dt = float(online.sample_dt)
    tic = time.process_time()
    methods = {"pid": None, **{f"{k:g}": integral_setpoint(k, dt, offset_bound) for k in grid}}
    res = compare_methods(
        methods,
        make_arm(build),
        robot_factory(build),
        controller_factory(build),
        trs,
        min(INTEGRATOR_TUNE_DURATION, float(build["duration"])),
        build["control_dt"],
        dt,
        generator=torch.Generator().manual_seed(0),
    )
    errors = {float(k): res["methods"][f"{k:g}"]["mean_error"] for k in grid}
    best = min(errors, key=errors.get)
    return {
        "ki": best,
        "errors": errors,
        "pid": res["methods"]["pid"]["mean_error"],
        "cpu_s": time.process_time() - tic,
    }


def online_factories(actor, online: OnlineConfig, offset_bound: float, sample_dt: float, ki_fn) -> dict:
    """``{method: f(trajectories, duration, calibrated) -> SetpointMethod}`` of :data:`ONLINE_METHODS`."""
    look, scale = list(online.lookahead), float(online.feature_scale)

    def cor(trs, base=None):
        return online_setpoint(
            actor,
            trs,
            look,
            sample_dt,
            scale,
            offset_bound,
            base=base,
            action=online.action,
            increment_bound=float(online.increment_bound),
        )

    return {
        "pid": lambda trs, d, cal: None,
        "calibrated": lambda trs, d, cal: cal,
        "online": lambda trs, d, cal: cor(trs),
        "integrator": lambda trs, d, cal: integral_setpoint(ki_fn(), sample_dt, offset_bound),
        "calibrated+online": lambda trs, d, cal: cor(trs, cal),
    }


__all__ = [
    "OnlineConfig",
    "ONLINE_METHODS",
    "DEFAULT_ONLINE_METHODS",
    "TRAJECTORY_SOURCES",
    "online_config",
    "validate_online",
    "generated_trajectories",
    "make_online_env",
    "evaluate_online",
    "tune_integrator",
    "online_factories",
    "pid_errors",
    "zero_policy",
]
