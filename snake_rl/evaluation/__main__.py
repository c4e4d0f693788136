"""Closed-loop evaluation of a trained run:

    python -m snake_rl.evaluation RUN_DIR [--duration S] [--rows heldout|train|all|0,3] [--conditions all|nominal] [--out FILE]
    python -m snake_rl.evaluation MODEL_BASED_RUN_DIR [--starts N] [--start-seed S] [--conditions all|nominal] [--out FILE]

``--checkpoint best`` evaluates ``checkpoints/best.pt`` (``train.keep_best``) instead of ``last.pt``.

Loads the run's actor (``RUN_DIR/checkpoints/last.pt``). For a data-driven run it loads the
database, rebuilds the arm and the data-generating controller from the database's build config
(:mod:`snake_rl.data.build`) and the desired paths (:func:`database_trajectories`), then runs
:func:`compare_closed_loop` (the corrector as the controller's set-point against the plain
controller) on the chosen rows for every plant condition. For a model-based (``snake_arm``) run it
runs :func:`snake_rl.evaluation.model_based.evaluate_plant_conditions` (the torque controller under
mass / length mismatch, an untrained disturbance and wider starts, beside PD + gravity
compensation). Both write ``RUN_DIR/closed_loop.md`` (a Markdown table) and ``closed_loop.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch


def load_actor(run_dir: Path, which: str = "last"):
    """``(actor, cfg, env)`` of a run: the trained actor (``which``: ``last`` = the run's last
    checkpoint, ``best`` = ``train.keep_best``'s best evaluation) and the env of its config."""
    from omegaconf import OmegaConf

    from snake_rl.agents import Agent
    from snake_rl.envs.dataset_kind import make_dataset_env
    from snake_rl.training import checkpoint as ckpt

    if which not in ("last", "best"):
        raise ValueError(f"which must be 'last' or 'best', got {which!r}")
    path = ckpt.checkpoint_path(str(run_dir)) if which == "last" else ckpt.best_checkpoint_path(str(run_dir))
    if not Path(path).is_file():
        raise SystemExit(f"no {which} checkpoint at {path}" + (" (train.keep_best was off, or the run had no "
                                                                "scored evaluation)" if which == "best" else ""))
    payload = ckpt.load(path)
    cfg = OmegaConf.create(payload["config"])
    if cfg.env.kind == "snake_arm":
        from snake_rl.training.envs import make_base_env

        env = make_base_env(cfg, 1, seed=0)
        agent = Agent(cfg, int(env.observation_spec["observation"].shape[-1]), env.action_spec_unbatched)
    else:
        env = make_dataset_env(cfg.env, 1)
        agent = Agent(cfg, 3, env.action_spec[0])
    agent.load_state_dict(payload["agent"])
    return agent.actor, cfg, env


#: Largest difference (m) between a regenerated trajectory and the database's x_des to accept it.
MATCH_TOL = 1e-5


def database_trajectories(db, rows, dyn):
    """The desired paths of database ``rows``: the build's own trajectories regenerated from its config
    when they reproduce the stored ``x_des`` (within :data:`MATCH_TOL`), else a Catmull-Rom spline
    through the stored ``x_des`` samples (the generator's code may have changed since the build).
    Returns ``(trajectories, sources)`` with ``sources[i]`` ``"regenerated"`` or ``"spline through x_des"``."""
    from snake_rl.data.trajectory_set import TrajectorySetConfig, make_trajectory_set
    from snake_rl.trajectories import CatmullRom

    build = db.meta["config"]
    try:
        regen, _, _ = make_trajectory_set(build["n_trajectories"], dyn.params.reach, float(build["duration"]),
                                          build["seed"], TrajectorySetConfig.from_dict(build.get("trajectories")))
    except Exception:  # a generator that no longer accepts the stored config
        regen = []
    t = db.samples.get("t")[0].to(torch.float64)
    out, sources = [], []
    for r in rows:
        x_des = db.samples.get("x_des")[r].to(torch.float64)
        if r < len(regen) and float((regen[r].positions(t) - x_des).abs().max()) < MATCH_TOL:
            out.append(regen[r])
            sources.append("regenerated")
        else:
            out.append(CatmullRom(x_des, knot_dt=float(db.sample_dt)))
            sources.append("spline through x_des")
    return out, sources


def main(argv=None) -> Path:
    from snake_rl.data.build import make_arm, make_controller
    from snake_rl.envs.dataset_kind import cached_database, split_rows
    from snake_rl.evaluation.closed_loop import DEFAULT_CONDITIONS, closed_loop_table, compare_closed_loop

    p = argparse.ArgumentParser(prog="python -m snake_rl.evaluation", description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir", type=Path)
    p.add_argument("--duration", type=float, default=None, help="seconds (default: the database's duration)")
    p.add_argument("--rows", default="heldout", help="heldout | train | all | comma-separated rows")
    p.add_argument("--conditions", default="all", help="all (nominal and +-20%% masses/lengths) | nominal")
    p.add_argument("--starts", type=int, default=None,
                   help="model-based runs: random starts per condition (default: the run's train.eval_envs)")
    p.add_argument("--start-seed", type=int, default=None,
                   help="model-based runs: seed of the random starts (default: the run's evaluation seed)")
    p.add_argument("--checkpoint", default="last", choices=["last", "best"],
                   help="the actor of checkpoints/last.pt (default) or of best.pt (train.keep_best)")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", type=Path, default=None, help="Markdown file (default RUN_DIR/closed_loop.md; JSON beside it)")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    actor, cfg, env = load_actor(args.run_dir, args.checkpoint)
    if cfg.env.kind == "snake_arm":
        return _model_based(args, actor, cfg)
    db = cached_database(cfg.env)
    build = db.meta["config"]
    train, held = split_rows(cfg.env, db.n_trajectories)
    rows = {"heldout": held, "train": train, "all": list(range(db.n_trajectories))}.get(args.rows)
    if rows is None:
        rows = [int(r) for r in args.rows.split(",")]
    if not rows:
        raise SystemExit(f"--rows {args.rows}: no trajectory selected")
    dyn = make_arm(build)
    duration = float(args.duration or build["duration"])
    trajs, sources = database_trajectories(db, rows, dyn)
    names = db.trajectory_names
    conditions = DEFAULT_CONDITIONS if args.conditions == "all" else DEFAULT_CONDITIONS[:1]
    res = compare_closed_loop(
        actor, dyn, lambda m: make_controller(build["controller"], m, build["control_dt"], build.get("controller_params"))[0],
        trajs, duration, build["control_dt"], build["sample_dt"], conditions=conditions,
        low=env.action_low, high=env.action_high)
    text = (f"Closed loop, {build['controller']} on rows {rows} ({', '.join(names[r] for r in rows)}; desired "
            f"path: {', '.join(sources)}), {duration:g} s, corrector from `{args.run_dir}` ({args.checkpoint} checkpoint)\n\n"
            + closed_loop_table(res) + "\n")
    return _write(args, text, res)


def _write(args, text: str, res) -> Path:
    out = args.out or args.run_dir / "closed_loop.md"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    out.with_suffix(".json").write_text(json.dumps(res, indent=2))
    print(text)
    return out


def _model_based(args, actor, cfg) -> Path:
    from snake_rl.evaluation.model_based import default_conditions, evaluate_plant_conditions, plant_conditions_table

    if args.starts is not None and args.starts < 1:
        raise SystemExit(f"--starts must be >= 1, got {args.starts}")
    conditions = default_conditions(cfg) if args.conditions == "all" else default_conditions(cfg)[:1]
    rows = evaluate_plant_conditions(actor, cfg, conditions, n_starts=args.starts, start_seed=args.start_seed)
    n = args.starts or int(cfg.train.eval_envs)
    text = (f"Closed loop, model-based run `{args.run_dir}` ({args.checkpoint} checkpoint; env disturbance {cfg.env.disturbance}, starts in "
            f"{list(cfg.env.init_q_range)} rad in training): the greedy actor against PD + gravity compensation "
            f"(nominal model), {n} random starts per condition (seed {args.start_seed if args.start_seed is not None else 'of the run'}), {int(cfg.env.max_steps)} steps of {cfg.env.dt} s\n\n"
            + plant_conditions_table(rows) + "\n")
    return _write(args, text, rows)


if __name__ == "__main__":
    main()
