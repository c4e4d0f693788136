"""The data-driven task (the paper's Section 4): a position corrector learned from the PID database.

Env: :class:`~snake_rl.envs.DatasetTrackingEnv` replaying a trajectory database (``env.database``,
or the cache directory of the build config, which :meth:`DatasetTrackingTask.prepare` builds before
the training loop, :mod:`snake_rl.data.cache`); observation = measured tip, action =
corrected position, reward = -|action - x_des|. Evaluation: the paper's data-set error (Table 2,
Figure 12) on the train and held-out rows, beside the PID's own error on the same samples; closed
loop: the corrector as the controller's set-point on the database's arm, under model mismatch.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

import torch

from snake_rl.checks import need
from snake_rl.data import transitions_view
from snake_rl.data.build import make_arm
from snake_rl.data.cache import cached_database, ensure_database
from snake_rl.dtypes import float_dtype
from snake_rl.envs.dataset_tracking import (
    CorrectorSpec,
    DatasetTrackingEnv,
    desired_velocity,
    split_rows,
    workspace_box,
)
from snake_rl.errors import ConfigError
from snake_rl.evaluation.dataset import evaluate_dataset, plot_dataset_eval
from snake_rl.tasks import closed_loop_online as online_mode
from snake_rl.tasks.base import Evaluation, Task
from snake_rl.tasks.dataset_closed_loop import (
    evaluate_methods,
    load_trajectory_file,
    run_methods,
)
from snake_rl.tasks.spec import (
    DEFAULT_TRAJECTORIES,
    QUERY_DT,
    CorrectorConfig,
    DatasetTrackingSpec,
)
from snake_rl.trajectories import CatmullRom
from snake_rl.trajectories.sets import TrajectorySetConfig, make_trajectory_set

#: Directory (below the run directory) of the Figure-12 plots of the evaluations.
FIGURE_DIR = "figures"
#: Largest difference (m) between a regenerated trajectory and the database's x_des to accept it.
MATCH_TOL = 1e-5


def corrector_config(env_cfg) -> CorrectorConfig:
    """``env.corrector`` of a config (the defaults for a run saved before the field existed)."""
    c = env_cfg.get("corrector") if hasattr(env_cfg, "get") else getattr(env_cfg, "corrector", None)
    out = CorrectorConfig(**{**CorrectorConfig().__dict__, **dict(c or {})})
    out.online = online_mode.online_config(out)
    return out


def is_online(env_cfg) -> bool:
    """``env.corrector.mode == "online"``."""
    return corrector_config(env_cfg).mode == "online"


def corrector_spec(env_cfg) -> CorrectorSpec:
    """The :class:`CorrectorSpec` of an env config."""
    c = corrector_config(env_cfg)
    return CorrectorSpec(inputs=c.input, action=c.action, velocity_scale=float(c.velocity_scale))


def action_box(env_cfg, db) -> tuple[torch.Tensor, torch.Tensor]:
    """The corrector's action bounds: the workspace box, or ``[-offset_bound, offset_bound]^3`` for offsets."""
    if corrector_config(env_cfg).action == "offset":
        high = torch.full((3,), float(corrector_config(env_cfg).offset_bound))
        return -high, high
    return workspace_box(db.samples, env_cfg.workspace, float(env_cfg.workspace_margin), db.meta.get("reach"))


def database(env_cfg):
    """The database of an env config: ``env.database``, or the cache directory of its build config
    (:func:`~snake_rl.data.cache.database_dir`), loaded through the LRU of loaded databases. Never
    builds: a missing cached database raises :class:`~snake_rl.data.DatabaseError` (the training
    entry point builds it first, :meth:`DatasetTrackingTask.prepare`)."""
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


class DatasetTrackingTask(DatasetTrackingSpec, Task):
    score_key, higher_is_better = "mean_error", False
    baseline_name = "pid"

    def prepare(self, cfg, progress: bool = True) -> None:
        """With ``env.database`` null: build the cache directory of ``env.build_n_trajectories`` and
        ``env.build_overrides`` when it is missing (:func:`~snake_rl.data.cache.ensure_database`:
        in this process, under the cache's file lock, with the build's progress bar)."""
        if not cfg.env.database:
            ensure_database(int(cfg.env.build_n_trajectories), cfg.env.build_overrides, progress=progress)

    def make_env(
        self, env_cfg, batch_size: int, device="cpu", seed: Optional[int] = None, split: str = "train"
    ) -> DatasetTrackingEnv:
        """The env on the ``split`` (``"train"`` or ``"heldout"``) rows of the config's database; with
        ``corrector.mode=online`` the closed-loop env on its robot (``split`` does not apply)."""
        db = database(env_cfg)
        if is_online(env_cfg):
            return self._online_env(env_cfg, db, batch_size, device, seed)
        selected = dict(zip(("train", "heldout"), rows(env_cfg, db.n_trajectories)))[split]
        need(
            bool(selected),
            f"env.{split}_trajectories" if split == "train" else "env.heldout_trajectories",
            f"a non-empty selection of the database's {db.n_trajectories} rows for the {split} env",
            selected,
        )
        need(
            int(env_cfg.samples_per_episode) <= db.n_samples - 1,
            "env.samples_per_episode",
            f"an integer in [1, {db.n_samples - 1}] (the database's {db.n_samples} samples per trajectory, minus one)",
            env_cfg.samples_per_episode,
        )
        return DatasetTrackingEnv(
            db.samples,
            trajectories=selected,
            samples_per_episode=int(env_cfg.samples_per_episode),
            start=env_cfg.start,
            num_envs=int(batch_size),
            workspace=env_cfg.workspace,
            workspace_margin=float(env_cfg.workspace_margin),
            reach=db.meta.get("reach"),
            corrector=corrector_spec(env_cfg),
            offset_bound=float(corrector_config(env_cfg).offset_bound),
            target=corrector_config(env_cfg).target,
            sample_dt=float(db.sample_dt),
            dtype=float_dtype(env_cfg.dtype),
            device=torch.device(device),
            seed=seed,
        )

    def episode_steps(self, env_cfg) -> int:
        return int(env_cfg.samples_per_episode)

    def sample_time(self, env_cfg) -> Optional[float]:
        return float(corrector_config(env_cfg).online.sample_dt) if is_online(env_cfg) else None

    def evaluate(self, actor, cfg, device, seed, episode=None, run_dir=None) -> Evaluation:
        """The greedy actor's ``mean_error``, ``error_var`` (the paper's MSE), ``mse``, ``rmse``,
        ``max_error``, ``n_samples`` on the train rows, the PID's ``pid_*`` on the same samples, and
        the same with a ``heldout_`` prefix on the held-out rows (NaN when there are none).
        ``env.eval_rows_plot`` train rows get a Figure-12 plot ``RUN_DIR/figures/fig12_ep<episode>_row<r>.png``
        when ``run_dir`` is given, returned as the figure ``fig12_row<r>`` (:class:`Evaluation`). Deterministic: ``seed`` is not used (every sample is evaluated).
        With ``corrector.mode=online``: :func:`~snake_rl.tasks.closed_loop_online.evaluate_online` on
        ``corrector.online.eval_envs`` greedy closed-loop episodes drawn with ``seed``."""
        db = database(cfg.env)
        if is_online(cfg.env):
            make, key = self._online_eval_env(cfg, db, device, seed)
            return Evaluation(online_mode.evaluate_online(actor, make, self.episode_steps(cfg.env), key))
        train, held = rows(cfg.env, db.n_trajectories)
        low, high = action_box(cfg.env, db)
        kw = dict(corrector=corrector_spec(cfg.env), sample_dt=float(db.sample_dt))
        res = evaluate_dataset(actor, db.samples, train, low, high, **kw)
        out = res.metrics()
        if held:
            out.update(evaluate_dataset(actor, db.samples, held, low, high, **kw).metrics(prefix="heldout_"))
        else:
            out.update({f"heldout_{k}": float("nan") for k in res.metrics()})
        figures = {}
        if run_dir is not None and int(cfg.env.eval_rows_plot) > 0:
            fig_dir = Path(run_dir) / FIGURE_DIR
            tag = f"ep{episode}" if episode is not None else "final"
            names = db.trajectory_names
            for k in range(min(int(cfg.env.eval_rows_plot), len(train))):
                r = train[k]
                figures[f"fig12_row{r}"] = plot_dataset_eval(
                    res,
                    fig_dir / f"fig12_{tag}_row{r}.png",
                    row=k,
                    title=f"{names[r] if r < len(names) else r}: {tag}, mean error {out['mean_error']:.4g} m",
                )
        return Evaluation(out, figures)

    def baseline_metrics(self, cfg, device, seed) -> dict[str, float]:
        """The PID's own error on the same samples (the ``pid_*`` columns of :meth:`evaluate`)."""
        db = database(cfg.env)
        if is_online(cfg.env):
            make, key = self._online_eval_env(cfg, db, device, seed)
            return {"mean_error": online_mode.pid_errors(make, self.episode_steps(cfg.env), key)["tip"]}
        train, _ = rows(cfg.env, db.n_trajectories)
        res = evaluate_dataset(lambda x: x, db.samples, train)
        return {"mean_error": res.metrics()["pid_mean_error"]}

    def offline_data(self, cfg, device):
        """The database's transitions on the train rows, re-sliced into ``env.samples_per_episode``
        episodes; actions are the set-points the PID was given."""
        if is_online(cfg.env):
            raise ConfigError(
                "config field train.offline must be false with env.corrector.mode=online: the online "
                "corrector collects its own transitions in closed loop"
            )
        db = database(cfg.env)
        train, _ = rows(cfg.env, db.n_trajectories)
        td = transitions_view(db, samples_per_episode=int(cfg.env.samples_per_episode))
        per = db.n_samples - 1
        idx = torch.cat([torch.arange(r * per, (r + 1) * per) for r in train])
        dtype = float_dtype(cfg.env.dtype)
        td = td[idx].to(device).apply(lambda x: x.to(dtype) if x.is_floating_point() else x)
        spec = corrector_spec(cfg.env)
        if (
            corrector_config(cfg.env).target == "x_set"
        ):  # the stored action is the target itself: reward -|x_set - x_set|
            td = td.clone()
            td.set(("next", "reward"), torch.zeros_like(td.get(("next", "reward"))))
        if spec.inputs == "paper" and spec.action == "position":
            return td
        # the corrector's own layout: features of this and the next sample, the action as an offset
        s = db.samples
        x_meas = s.get("x_meas").to(dtype)
        feats = spec.observation(x_meas, desired_velocity(s.get("x_des").to(dtype), float(db.sample_dt)))
        now = feats[:, :-1].reshape(-1, spec.obs_dim)[idx].to(device)
        nxt = feats[:, 1:].reshape(-1, spec.obs_dim)[idx].to(device)
        td = td.clone()
        if spec.action == "offset":
            td.set("action", td.get("action") - x_meas[:, :-1].reshape(-1, 3)[idx].to(device))
        td.set("observation", now)
        td.set(("next", "observation"), nxt)
        return td

    # ------------------------------------------------------------------ closed loop
    def evaluate_closed_loop(self, actor, cfg, env, args) -> tuple[str, Any]:
        """The methods of :mod:`snake_rl.tasks.dataset_closed_loop` on the run's robot (``--conditions`` does
        not apply); an online run's: :data:`~snake_rl.tasks.closed_loop_online.ONLINE_METHODS`."""
        db = database(cfg.env)
        train, _ = rows(cfg.env, db.n_trajectories)
        trajectories = self._closed_loop_trajectories(cfg, db, args)
        head = f"Corrector from `{args.run_dir}` ({args.checkpoint} checkpoint). "
        if args.sample_dt is None:
            online = is_online(cfg.env)
            args.sample_dt = float(corrector_config(cfg.env).online.sample_dt) if online else QUERY_DT
        if is_online(cfg.env):
            text, res = self._online_closed_loop(actor, cfg, db, train, trajectories, args)
            return head + text, res
        low, high = env.action_low, env.action_high
        text, res = evaluate_methods(actor, corrector_spec(cfg.env), low, high, db, train, trajectories, args)
        return head + text, res

    def _closed_loop_trajectories(self, cfg, db, args) -> list:
        """``[(name, Trajectory, duration)]`` of ``--rows`` or ``--trajectories``."""
        train, held = rows(cfg.env, db.n_trajectories)
        if args.rows is None:
            return load_trajectory_file(args.trajectories or DEFAULT_TRAJECTORIES)
        selected = {"heldout": held, "train": train, "all": list(range(db.n_trajectories))}.get(args.rows)
        if selected is None:
            try:
                selected = [int(r) for r in args.rows.split(",")]
            except ValueError:
                raise ConfigError(
                    f"--rows must be heldout, train, all or comma-separated row numbers, got {args.rows!r}"
                ) from None
        if not selected or any(not 0 <= r < db.n_trajectories for r in selected):
            raise ConfigError(
                f"--rows {args.rows}: select rows in [0, {db.n_trajectories - 1}] (the run holds out {held})"
            )
        trs, _ = database_trajectories(db, selected, make_arm(db.meta["config"]))
        names = db.trajectory_names
        dur = float(db.meta["config"]["duration"])
        return [(f"row {r}: {names[r] if r < len(names) else r}", tr, dur) for r, tr in zip(selected, trs)]

    # ------------------------------------------------------------------ corrector.mode=online
    def _online_pool(self, env_cfg, db) -> list:
        """The online env's training trajectories (``corrector.online.trajectories``), never the held-out set."""
        o = corrector_config(env_cfg).online
        if o.trajectories == "database":
            train, _ = rows(env_cfg, db.n_trajectories)
            return database_trajectories(db, train, make_arm(db.meta["config"]))[0]
        return online_mode.generated_trajectories(db, o)

    def _online_env(self, env_cfg, db, batch_size: int, device, seed, pool=None):
        c = corrector_config(env_cfg)
        return online_mode.make_online_env(
            db,
            self._online_pool(env_cfg, db) if pool is None else pool,
            c.online,
            float(c.offset_bound),
            int(env_cfg.samples_per_episode),
            int(batch_size),
            float_dtype(env_cfg.dtype),
            device,
            seed,
        )

    def _online_eval_env(self, cfg, db, device, seed):
        """``(make_env, key)``: the evaluation's env factory (fixed ``seed``) and its cache key."""
        pool = self._online_pool(cfg.env, db)
        n = int(corrector_config(cfg.env).online.eval_envs)
        key = (repr(sorted(dict(cfg.env).items(), key=str)), int(seed), str(device))
        return (lambda: self._online_env(cfg.env, db, n, device, seed, pool)), key

    def _online_closed_loop(self, actor, cfg, db, train, trajectories, args) -> tuple[str, Any]:
        c = corrector_config(cfg.env)
        o = c.online
        if abs(float(args.sample_dt) - float(o.sample_dt)) > 1e-9:
            raise ConfigError(
                f"--sample-dt must be the online corrector's env.corrector.online.sample_dt ({o.sample_dt} s): "
                f"its look-ahead and its held offset are counted in those samples, got {args.sample_dt}"
            )
        tuned: dict = {}

        def ki() -> float:
            if args.integrator_ki is not None:
                return float(args.integrator_ki)
            if not tuned:
                tuned.update(online_mode.tune_integrator(db, self._online_pool(cfg.env, db), o, float(c.offset_bound)))
            return tuned["ki"]

        factories = online_mode.online_factories(actor, o, float(c.offset_bound), float(o.sample_dt), ki)
        note = f", online corrector (offset bound {c.offset_bound:g} m, look-ahead {list(o.lookahead)} samples)"
        text, res = run_methods(db, train, trajectories, args, factories, online_mode.DEFAULT_ONLINE_METHODS, note)
        if tuned:
            grid = ", ".join(f"ki={k:g}: {1e3 * v:.3f} mm" for k, v in tuned["errors"].items())
            text += (
                f"\nIntegrator gain ki={tuned['ki']:g} 1/s, tuned on {online_mode.INTEGRATOR_TUNE_TRAJECTORIES} "
                f"training trajectories x {online_mode.INTEGRATOR_TUNE_DURATION:g} s (PID {1e3 * tuned['pid']:.3f} mm; "
                f"{grid}; {tuned['cpu_s']:.0f} s CPU)\n"
            )
            res["integrator"] = tuned
        elif args.integrator_ki is not None:
            res["integrator"] = {"ki": float(args.integrator_ki)}
        return text, res
