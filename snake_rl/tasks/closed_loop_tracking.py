"""The closed-loop tracking task (``env.kind=closed_loop_tracking``; the paper's "continuous learning"):
a residual corrector learned online, in closed loop on the database's robot.

* env: :class:`~snake_rl.envs.closed_loop_tracking.ClosedLoopTrackingEnv` running the database's
  controller (``controller``, ``controller_params``, ``control_dt`` of its build, on the nominal
  arm) on the database's robot (``plant`` + ``plant_seed``: :func:`snake_rl.data.build.make_plant`),
  one row per trajectory, each env step one ``env.sample_dt``; the trajectories are drawn
  (seeded) from the build's generators with ``env.trajectory_seed`` (``env.trajectories:
  generated``) or are the database's train rows (``database``), never the held-out set;
* evaluation during training (:func:`evaluate_residual`): greedy episodes on ``env.eval_envs``
  rows from a fixed seed, the true tip error against the same episodes with a zero offset (the
  database's controller alone: the baseline);
* closed-loop evaluation (``python -m snake_rl.evaluation RUN_DIR``): the methods of
  :data:`~snake_rl.tasks.spec.CLOSED_LOOP_METHODS` in one batched closed loop
  (:func:`snake_rl.evaluation.tracking.run_methods`), the integrator's gain tuned on training
  trajectories (:func:`tune_integrator`) unless ``--integrator-ki`` is given, the preview integrator's
  gains from the preset of the inner loop (``env.inner_loop`` or ``--inner-loop``:
  :mod:`snake_rl.evaluation.peers`).

Offline (``train.offline=true``, ``+experiment=offline_residual``): the same corrector learned from a
residual log alone (:mod:`snake_rl.data.residual_log`: the MDP recorded under an excitation policy),
``env.log`` or the cache's log of the env (``env.log_build``), which :meth:`ClosedLoopTrackingTask.prepare`
builds when missing.

No warm start from a dataset-tracking corrector: those read the measured tip (and the desired
velocity) and output a position or an offset from it, this one reads the desired path ahead, the
tracking error and its previous offset; the networks' inputs differ in size and meaning.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Optional

import torch

from snake_rl.checks import need
from snake_rl.data.build import make_arm
from snake_rl.data.cache import database_path
from snake_rl.data.importing import has_robot_model, refuse_without_robot
from snake_rl.data.residual_log import check_matches, ensure_residual_log, load_residual_log, log_dir, n_rows
from snake_rl.data.storage import is_database_dir
from snake_rl.dtypes import float_dtype
from snake_rl.envs.closed_loop_tracking import ClosedLoopTrackingEnv, residual_action_spec
from snake_rl.errors import ConfigError
from snake_rl.evaluation.peers import guarded_scores, inner_loop_params, preview_gains, preview_integral_setpoint
from snake_rl.evaluation.rollouts import greedy_rollout
from snake_rl.evaluation.tracking import (
    controller_factory,
    integral_setpoint,
    residual_setpoint,
    robot_factory,
    run_methods,
)
from snake_rl.tasks.base import Evaluation
from snake_rl.tasks.database import DatabaseTask, database, database_trajectories, evaluation_trajectories, rows
from snake_rl.tasks.spec import DEFAULT_CLOSED_LOOP_METHODS, ClosedLoopTrackingSpec, residual_log_config
from snake_rl.trajectories.sets import TrajectorySetConfig, make_trajectory_set

#: The integrator's gain grid (1/s) and its tuning runs: the first trajectories of the training
#: pool, from t = 0, on the database's robot (training data only).
INTEGRATOR_GRID = (0.5, 1.0, 2.0, 4.0, 8.0)
INTEGRATOR_TUNE_TRAJECTORIES = 4
INTEGRATOR_TUNE_DURATION = 40.0


def generated_trajectories(db, env_cfg) -> list:
    """The generated training pool: the build's trajectory generators drawn with ``env.trajectory_seed``."""
    build = db.meta["config"]
    trs, _, _ = make_trajectory_set(
        int(env_cfg.n_trajectories),
        make_arm(build).params.reach,
        float(build["duration"]),
        int(env_cfg.trajectory_seed),
        TrajectorySetConfig.from_dict(build.get("trajectories")),
    )
    return trs


def training_trajectories(env_cfg, db) -> list:
    """The env's training trajectories (``env.trajectories``), never the held-out set."""
    if env_cfg.trajectories == "database":
        train, _ = rows(env_cfg, db.n_trajectories)
        return database_trajectories(db, train, make_arm(db.meta["config"]))[0]
    return generated_trajectories(db, env_cfg)


def make_tracking_env(
    env_cfg,
    db,
    pool: list,
    batch_size: int,
    device="cpu",
    seed=None,
    plant_seed=None,
) -> ClosedLoopTrackingEnv:
    """The env of ``env_cfg`` on the database's robot and controller along ``pool`` (errors name the config fields)."""
    refuse_without_robot(db.meta, "env.kind=closed_loop_tracking (online, in closed loop on the robot)")
    build = db.meta["config"]
    duration = float(build["duration"])
    every = float(env_cfg.sample_dt) / float(build["control_dt"])
    need(
        every >= 1 and abs(every - round(every)) < 1e-6 * every,
        "env.sample_dt",
        f"a positive multiple of the database's control_dt ({build['control_dt']} s)",
        env_cfg.sample_dt,
    )
    lookahead = [int(h) for h in env_cfg.lookahead]
    n_max = int(round(duration / float(env_cfg.sample_dt))) - max(lookahead)
    need(
        int(env_cfg.samples_per_episode) <= n_max,
        "env.samples_per_episode",
        f"an integer in [1, {n_max}] (the {duration:g} s trajectories in {env_cfg.sample_dt} s samples, "
        "less the largest lookahead)",
        env_cfg.samples_per_episode,
    )
    if plant_seed is None:
        plant_seed = env_cfg.get("plant_seed")
    return ClosedLoopTrackingEnv(
        make_arm(build),
        robot_factory(build, plant_seed),
        controller_factory(build, inner_loop_params(build, env_cfg.get("inner_loop", "default"))),
        pool,
        duration,
        control_dt=float(build["control_dt"]),
        sample_dt=float(env_cfg.sample_dt),
        samples_per_episode=int(env_cfg.samples_per_episode),
        lookahead=lookahead,
        offset_bound=float(env_cfg.offset_bound),
        action=str(env_cfg.action),
        increment_bound=float(env_cfg.increment_bound),
        feature_scale=float(env_cfg.feature_scale),
        reward=str(env_cfg.reward),
        start=str(env_cfg.start),
        num_envs=int(batch_size),
        dtype=float_dtype(env_cfg.dtype),
        device=torch.device(device),
        seed=seed,
        backend=str(build.get("backend", "auto")),
    )


def check_offline(env_cfg) -> None:
    """A residual log holds offsets (``env.action=offset``) along the generated pool (``env.trajectories=generated``)."""
    need(
        env_cfg.action == "offset", "env.action", "offset with train.offline=true (a log holds offsets)", env_cfg.action
    )
    need(
        env_cfg.trajectories == "generated",
        "env.trajectories",
        "generated with train.offline=true (the log's pool)",
        env_cfg.trajectories,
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


def evaluate_residual(actor, make_env, steps: int, key) -> dict[str, float]:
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


def tune_integrator(
    db, pool: list, sample_dt: float, offset_bound: float, grid=INTEGRATOR_GRID, controller_params=None
) -> dict:
    """The integrator's gain from ``grid`` with the least mean true tip error on the first
    :data:`INTEGRATOR_TUNE_TRAJECTORIES` training trajectories, :data:`INTEGRATOR_TUNE_DURATION` s
    each, on the database's robot. Returns ``{"ki", "errors": {ki: m}, "pid": m, "cpu_s"}``."""
    build = db.meta["config"]
    trs = pool[:INTEGRATOR_TUNE_TRAJECTORIES]
    dt = float(sample_dt)
    tic = time.process_time()
    methods = {"pid": None, **{f"{k:g}": integral_setpoint(k, dt, offset_bound) for k in grid}}
    loop = {
        "dyn": make_arm(build),
        "plant": robot_factory(build),
        "trajectories": trs,
        "duration": min(INTEGRATOR_TUNE_DURATION, float(build["duration"])),
        "control_dt": build["control_dt"],
        "sample_dt": dt,
    }
    scores = guarded_scores(methods, loop, controller_factory(build, controller_params))
    errors = {float(k): scores[f"{k:g}"] for k in grid}
    best = min(errors, key=errors.get)
    return {
        "ki": best,
        "errors": errors,
        "pid": scores["pid"],
        "cpu_s": time.process_time() - tic,
    }


def method_factories(actor, env_cfg, ki_fn, preview=None) -> dict:
    """``{method: f(trajectories, duration, calibrated) -> SetpointMethod}`` of
    :data:`~snake_rl.tasks.spec.CLOSED_LOOP_METHODS` (``online``: the learned residual corrector;
    ``preview``: the preview integrator's ``{"ki", "kp", "horizon"}``, which its two methods need:
    :func:`snake_rl.evaluation.peers.preview_gains` of the inner loop)."""
    pv = dict(preview or {})
    look, scale = [int(h) for h in env_cfg.lookahead], float(env_cfg.feature_scale)
    dt, bound = float(env_cfg.sample_dt), float(env_cfg.offset_bound)

    def cor(trs, base=None):
        return residual_setpoint(
            actor,
            trs,
            look,
            dt,
            scale,
            bound,
            base=base,
            action=str(env_cfg.action),
            increment_bound=float(env_cfg.increment_bound),
        )

    return {
        "pid": lambda trs, d, cal: None,
        "calibrated": lambda trs, d, cal: cal,
        "online": lambda trs, d, cal: cor(trs),
        "integrator": lambda trs, d, cal: integral_setpoint(ki_fn(), dt, bound),
        "calibrated+online": lambda trs, d, cal: cor(trs, cal),
        "preview": lambda trs, d, cal: preview_integral_setpoint(pv["ki"], pv["kp"], pv["horizon"], dt, trs, bound),
        "calibrated+preview": lambda trs, d, cal: preview_integral_setpoint(
            pv["ki"], pv["kp"], pv["horizon"], dt, trs, bound, base=cal
        ),
    }


class ClosedLoopTrackingTask(ClosedLoopTrackingSpec, DatabaseTask):
    score_key, higher_is_better = "mean_error", False
    baseline_name = "pid"

    def make_env(self, env_cfg, batch_size: int, device="cpu", seed: Optional[int] = None) -> ClosedLoopTrackingEnv:
        db = database(env_cfg)
        refuse_without_robot(db.meta, "env.kind=closed_loop_tracking (online, in closed loop on the robot)")
        return make_tracking_env(env_cfg, db, training_trajectories(env_cfg, db), batch_size, device, seed)

    def simulated(self, env_cfg) -> bool:
        """False when ``env.database`` has no robot model (imported from a robot's logs): an offline
        run then learns from ``env.log`` with no simulator (:meth:`agent_specs`)."""
        return has_robot_model(database(env_cfg).meta)

    def agent_specs(self, env_cfg, env=None):
        """The env's specs; with no simulator (:meth:`simulated`) the observation size of the residual
        log's metadata (checked against the env's MDP) and the env's action box."""
        if env is not None or self.simulated(env_cfg):
            return super().agent_specs(env_cfg, env)
        log = self.residual_log(env_cfg)
        return int(log.meta["observation_dim"]), residual_action_spec(dtype=float_dtype(env_cfg.dtype))

    def episode_steps(self, env_cfg) -> int:
        return int(env_cfg.samples_per_episode)

    def sample_time(self, env_cfg) -> Optional[float]:
        return float(env_cfg.sample_dt)

    def _eval_env(self, cfg, db, device, seed):
        """``(make_env, key)``: the evaluation's env factory (``env.eval_envs`` rows, fixed ``seed``) and its cache key."""
        pool = training_trajectories(cfg.env, db)
        n = int(cfg.env.eval_envs)
        key = (repr(sorted(dict(cfg.env).items(), key=str)), int(seed), str(device))
        return (lambda: make_tracking_env(cfg.env, db, pool, n, device, seed)), key

    def evaluate(self, actor, cfg, device, seed, episode=None, run_dir=None) -> Evaluation:
        """:func:`evaluate_residual` on ``env.eval_envs`` greedy closed-loop episodes drawn with ``seed``; no figures."""
        make, key = self._eval_env(cfg, database(cfg.env), device, seed)
        return Evaluation(evaluate_residual(actor, make, self.episode_steps(cfg.env), key))

    def baseline_metrics(self, cfg, device, seed) -> dict[str, float]:
        """The database's controller alone (a zero offset) on the same episodes as :meth:`evaluate`."""
        make, key = self._eval_env(cfg, database(cfg.env), device, seed)
        return {"mean_error": pid_errors(make, self.episode_steps(cfg.env), key)["tip"]}

    def prepare(self, cfg, progress: bool = True) -> None:
        """The database (:meth:`DatabaseTask.prepare`), and with ``train.offline=true`` and ``env.log``
        null the cache's residual log of the env (:func:`~snake_rl.data.residual_log.ensure_residual_log`),
        built when missing."""
        super().prepare(cfg, progress)
        if cfg.train.offline and not cfg.env.log:
            check_offline(cfg.env)
            ensure_residual_log(self._database_dir(cfg.env), residual_log_config(cfg.env), progress=progress)

    @staticmethod
    def _database_dir(env_cfg) -> Path:
        return database_path(env_cfg.database, int(env_cfg.build_n_trajectories), env_cfg.build_overrides)

    def residual_log_path(self, env_cfg) -> Path:
        """The directory of the run's residual log: ``env.log``, or the cache's log of the env."""
        return Path(env_cfg.log or log_dir(self._database_dir(env_cfg), residual_log_config(env_cfg)))

    def residual_log(self, env_cfg):
        """The run's residual log (:meth:`residual_log_path`), checked against the env's MDP."""
        check_offline(env_cfg)
        path = self.residual_log_path(env_cfg)
        if not is_database_dir(Path(path)):
            raise ConfigError(
                f"config field env.log: no residual log at {path} (python -m snake_rl.train builds the cache's "
                "log before training; or build one with python -m snake_rl.data.build_residual database=DB out=DIR)"
            )
        log = load_residual_log(path)
        check_matches(log, env_cfg, database(env_cfg).meta["config"])
        return log

    def offline_data(self, cfg, device):
        """``train.offline=true``: the residual log's transitions (the env's layout; the logged offsets
        as actions), in the env's dtype on ``device``. No closed loop runs to learn.

        An imported log (``source: import``, a robot's: :mod:`snake_rl.data.residual_import`) keeps its
        held-out rows (``env.heldout_trajectories`` of its rows, :func:`rows`) from the learner, since
        the replay on them (``python -m snake_rl.evaluation.offline``) is its only evaluation; a
        simulated log is learned whole (its evaluation is the closed loop on held-out paths)."""
        log = self.residual_log(cfg.env)
        td = log.transitions
        if log.meta.get("source") == "import":
            _, held = rows(cfg.env, n_rows(log))
            keep = ~torch.isin(td.get("trajectory_id"), torch.as_tensor(held, dtype=torch.int64))
            need(
                bool(keep.any()),
                "env.heldout_trajectories",
                f"rows leaving transitions to learn from (the log {log.path} holds rows "
                f"{sorted(int(r) for r in td.get('trajectory_id').unique())})",
                list(cfg.env.heldout_trajectories or []),
            )
            td = td[keep]
        dtype = float_dtype(cfg.env.dtype)
        return td.to(device).apply(lambda x: x.to(dtype) if x.is_floating_point() else x)

    def evaluate_closed_loop(self, actor, cfg, env, options, run_dir, checkpoint="last") -> tuple[str, Any]:
        """The methods of :data:`~snake_rl.tasks.spec.CLOSED_LOOP_METHODS` (``options.methods``, default
        :data:`~snake_rl.tasks.spec.DEFAULT_CLOSED_LOOP_METHODS`) on the run's robot, set-points every
        ``env.sample_dt`` (the only ``options.sample_dt`` accepted: the look-ahead and the held offset
        are counted in those samples); ``options`` a :class:`~snake_rl.tasks.spec.ClosedLoopTrackingEvaluationOptions`."""
        c = cfg.env
        refuse_without_robot(database(c).meta, "the closed-loop evaluation (python -m snake_rl.evaluation)")
        if options.sample_dt is not None and abs(float(options.sample_dt) - float(c.sample_dt)) > 1e-9:
            raise ConfigError(
                f"--sample-dt must be the run's env.sample_dt ({c.sample_dt} s): its look-ahead and its held "
                f"offset are counted in those samples, got {options.sample_dt}"
            )
        db = database(c)
        train, _ = rows(c, db.n_trajectories)
        trajectories = evaluation_trajectories(c, db, options.rows, options.trajectories)
        inner = options.inner_loop or c.get("inner_loop", "default")
        inner_params = inner_loop_params(db.meta["config"], inner)
        head = f"Corrector from `{run_dir}` ({checkpoint} checkpoint), inner loop {inner}. "
        tuned: dict = {}

        def ki() -> float:
            if options.integrator_ki is not None:
                return float(options.integrator_ki)
            if not tuned:
                tuned.update(
                    tune_integrator(
                        db,
                        training_trajectories(c, db),
                        c.sample_dt,
                        float(c.offset_bound),
                        controller_params=inner_params,
                    )
                )
            return tuned["ki"]

        note = f", online corrector (offset bound {c.offset_bound:g} m, look-ahead {list(c.lookahead)} samples)"
        text, res = run_methods(
            db,
            train,
            trajectories,
            method_factories(actor, c, ki, preview_gains(inner)),
            options.methods,
            DEFAULT_CLOSED_LOOP_METHODS,
            note,
            plant=options.plant if options.plant is not None else c.get("plant_seed"),
            seeds=options.seeds,
            noise_seed=options.noise_seed,
            duration=options.duration,
            sample_dt=float(c.sample_dt),
            controller_params=inner_params,
        )
        res["inner_loop"] = {"name": inner, "params": inner_params}
        if options.methods is None or "preview" in options.methods:
            res["preview"] = preview_gains(inner)
        if tuned:
            grid = ", ".join(f"ki={k:g}: {1e3 * v:.3f} mm" for k, v in tuned["errors"].items())
            text += (
                f"\nIntegrator gain ki={tuned['ki']:g} 1/s, tuned on {INTEGRATOR_TUNE_TRAJECTORIES} "
                f"training trajectories x {INTEGRATOR_TUNE_DURATION:g} s (PID {1e3 * tuned['pid']:.3f} mm; "
                f"{grid}; {tuned['cpu_s']:.0f} s CPU)\n"
            )
            res["integrator"] = tuned
        elif options.integrator_ki is not None:
            res["integrator"] = {"ki": float(options.integrator_ki)}
        return head + text, res
