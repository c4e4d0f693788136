"""The data-driven task (the paper's Section 4): a position corrector learned from the PID database.

Env: :class:`~snake_rl.envs.DatasetTrackingEnv` replaying a trajectory database (found by path or
built once into the cache, :mod:`snake_rl.data.cache`); observation = measured tip, action =
corrected position, reward = -|action - x_des|. Evaluation: the paper's data-set error (Table 2,
Figure 12) on the train and held-out rows, beside the PID's own error on the same samples; closed
loop: the corrector as the controller's set-point on the database's arm, under model mismatch.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional

import torch

from snake_rl.checks import choice, float_range, need, pos_int
from snake_rl.data import transitions_view
from snake_rl.data.build import make_arm, make_controller
from snake_rl.data.cache import cached_database
from snake_rl.data.trajectory_set import TrajectorySetConfig, make_trajectory_set
from snake_rl.dtypes import FLOAT_DTYPES, float_dtype
from snake_rl.envs.dataset_tracking import START_MODES, WORKSPACE_MODES, DatasetTrackingEnv, split_rows, workspace_box
from snake_rl.errors import ConfigError
from snake_rl.evaluation.closed_loop import MISMATCH_CONDITIONS, closed_loop_table, compare_closed_loop
from snake_rl.evaluation.dataset import evaluate_dataset, plot_dataset_eval
from snake_rl.tasks.base import EnvConfig, Task
from snake_rl.trajectories import CatmullRom

#: Directory (below the run directory) of the Figure-12 plots of the evaluations.
FIGURE_DIR = "figures"
#: Largest difference (m) between a regenerated trajectory and the database's x_des to accept it.
MATCH_TOL = 1e-5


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
        heldout_trajectories: rows kept for evaluation only (negative: from the end; ``None``:
            every row not trained on).
        workspace, workspace_margin: the action box (:func:`workspace_box`); ``reach`` mode uses
            the arm's reach stored in the database metadata.
        eval_rows_plot: how many train rows get a Figure-12 plot at each evaluation.
        dtype: ``float32`` or ``float64``.
    """

    kind: str = "dataset_tracking"
    database: Optional[str] = None
    build_n_trajectories: int = 8
    build_overrides: Dict[str, Any] = field(default_factory=dict)
    samples_per_episode: int = 100
    start: str = "random"
    train_trajectories: Optional[List[int]] = None
    heldout_trajectories: Optional[List[int]] = field(default_factory=lambda: [-2, -1])
    workspace: str = "data"
    workspace_margin: float = 0.05
    eval_rows_plot: int = 1
    dtype: str = "float32"


def database(env_cfg):
    """The database of an env config (loaded once per process; built into the cache when missing)."""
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
        regen, _, _ = make_trajectory_set(build["n_trajectories"], dyn.params.reach, float(build["duration"]),
                                          build["seed"], TrajectorySetConfig.from_dict(build.get("trajectories")))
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


class DatasetTrackingTask(Task):
    name = "dataset_tracking"
    schema = DatasetTrackingEnvConfig
    score_key, higher_is_better = "mean_error", False
    baseline_name = "pid"

    def validate(self, env_cfg) -> None:
        pos_int(env_cfg, "env", "samples_per_episode")
        pos_int(env_cfg, "env", "build_n_trajectories")
        choice(env_cfg, "env", "start", START_MODES)
        choice(env_cfg, "env", "workspace", WORKSPACE_MODES)
        float_range(env_cfg, "env", "workspace_margin", 0.0, float("inf"), hi_open=True)
        pos_int(env_cfg, "env", "eval_rows_plot", 0)
        choice(env_cfg, "env", "dtype", tuple(FLOAT_DTYPES))

    def make_env(self, env_cfg, batch_size: int, device="cpu", seed: Optional[int] = None,
                 split: str = "train") -> DatasetTrackingEnv:
        """The env on the ``split`` (``"train"`` or ``"heldout"``) rows of the config's database."""
        db = database(env_cfg)
        selected = dict(zip(("train", "heldout"), rows(env_cfg, db.n_trajectories)))[split]
        need(bool(selected), f"env.{split}_trajectories" if split == "train" else "env.heldout_trajectories",
             f"a non-empty selection of the database's {db.n_trajectories} rows for the {split} env", selected)
        need(int(env_cfg.samples_per_episode) <= db.n_samples - 1, "env.samples_per_episode",
             f"an integer in [1, {db.n_samples - 1}] (the database's {db.n_samples} samples per trajectory, minus one)",
             env_cfg.samples_per_episode)
        return DatasetTrackingEnv(
            db.samples, trajectories=selected, samples_per_episode=int(env_cfg.samples_per_episode),
            start=env_cfg.start, num_envs=int(batch_size), workspace=env_cfg.workspace,
            workspace_margin=float(env_cfg.workspace_margin), reach=db.meta.get("reach"),
            dtype=float_dtype(env_cfg.dtype), device=torch.device(device), seed=seed,
        )

    def episode_steps(self, env_cfg) -> int:
        return int(env_cfg.samples_per_episode)

    def evaluate(self, actor, cfg, device, seed, episode=None, run_dir=None) -> dict[str, float]:
        """The greedy actor's ``mean_error``, ``error_var`` (the paper's MSE), ``mse``, ``rmse``,
        ``max_error``, ``n_samples`` on the train rows, the PID's ``pid_*`` on the same samples, and
        the same with a ``heldout_`` prefix on the held-out rows (NaN when there are none).
        ``env.eval_rows_plot`` train rows get a Figure-12 plot ``RUN_DIR/figures/fig12_ep<episode>_row<r>.png``
        when ``run_dir`` is given. Deterministic: ``seed`` is not used (every sample is evaluated)."""
        db = database(cfg.env)
        train, held = rows(cfg.env, db.n_trajectories)
        low, high = workspace_box(db.samples, cfg.env.workspace, float(cfg.env.workspace_margin), db.meta.get("reach"))
        res = evaluate_dataset(actor, db.samples, train, low, high)
        out = res.metrics()
        if held:
            out.update(evaluate_dataset(actor, db.samples, held, low, high).metrics(prefix="heldout_"))
        else:
            out.update({f"heldout_{k}": float("nan") for k in res.metrics()})
        if run_dir is not None and int(cfg.env.eval_rows_plot) > 0:
            fig_dir = Path(run_dir) / FIGURE_DIR
            tag = f"ep{episode}" if episode is not None else "final"
            names = db.trajectory_names
            for k in range(min(int(cfg.env.eval_rows_plot), len(train))):
                r = train[k]
                plot_dataset_eval(res, fig_dir / f"fig12_{tag}_row{r}.png", row=k,
                                  title=f"{names[r] if r < len(names) else r}: {tag}, mean error {out['mean_error']:.4g} m")
        return out

    def baseline_metrics(self, cfg, device, seed) -> dict[str, float]:
        """The PID's own error on the same samples (the ``pid_*`` columns of :meth:`evaluate`)."""
        db = database(cfg.env)
        train, _ = rows(cfg.env, db.n_trajectories)
        res = evaluate_dataset(lambda x: x, db.samples, train)
        return {"mean_error": res.metrics()["pid_mean_error"]}

    def offline_data(self, cfg, device):
        """The database's transitions on the train rows, re-sliced into ``env.samples_per_episode``
        episodes; actions are the set-points the PID was given."""
        db = database(cfg.env)
        train, _ = rows(cfg.env, db.n_trajectories)
        td = transitions_view(db, samples_per_episode=int(cfg.env.samples_per_episode))
        per = db.n_samples - 1
        idx = torch.cat([torch.arange(r * per, (r + 1) * per) for r in train])
        dtype = float_dtype(cfg.env.dtype)
        return td[idx].to(device).apply(lambda x: x.to(dtype) if x.is_floating_point() else x)

    # ------------------------------------------------------------------ closed loop
    def add_evaluation_arguments(self, group: argparse._ArgumentGroup) -> None:
        group.add_argument("--duration", type=float, default=None, help="seconds (default: the database's duration)")
        group.add_argument("--rows", default="heldout", help="heldout | train | all | comma-separated rows")

    def evaluate_closed_loop(self, actor, cfg, env, args) -> tuple[str, Any]:
        db = database(cfg.env)
        build = db.meta["config"]
        train, held = rows(cfg.env, db.n_trajectories)
        selected = {"heldout": held, "train": train, "all": list(range(db.n_trajectories))}.get(args.rows)
        if selected is None:
            try:
                selected = [int(r) for r in args.rows.split(",")]
            except ValueError:
                raise ConfigError(f"--rows must be heldout, train, all or comma-separated row numbers, got {args.rows!r}")
        if not selected:
            raise ConfigError(f"--rows {args.rows}: no trajectory selected (the run holds out {held})")
        dyn = make_arm(build)
        duration = float(args.duration or build["duration"])
        trajs, sources = database_trajectories(db, selected, dyn)
        names = db.trajectory_names
        conditions = MISMATCH_CONDITIONS if args.conditions == "all" else MISMATCH_CONDITIONS[:1]
        res = compare_closed_loop(
            actor, dyn,
            lambda m: make_controller(build["controller"], m, build["control_dt"], build.get("controller_params"))[0],
            trajs, duration, build["control_dt"], build["sample_dt"], conditions=conditions,
            low=env.action_low, high=env.action_high)
        text = (f"Closed loop, {build['controller']} on rows {selected} ({', '.join(names[r] for r in selected)}; "
                f"desired path: {', '.join(sources)}), {duration:g} s, corrector from `{args.run_dir}` "
                f"({args.checkpoint} checkpoint)\n\n" + closed_loop_table(res) + "\n")
        return text, res
