"""The data-driven pipeline in one command: build the realistic database, train the corrector, evaluate it in closed loop.

    python scripts/data_driven_pipeline.py OUT_DIR [--experiment data_driven] [--n-trajectories 8]
        [--episodes 3000] [--build-override KEY=VALUE ...] [--seeds 1] [--train-override KEY=VALUE ...]

1. ``python -m snake_rl.data.build out=OUT_DIR/db n_trajectories=N <env.build_overrides>`` (the data-driven
   default: the realistic robot under the joint-space PID, ``conf/env/dataset_tracking.yaml``; skipped when
   ``OUT_DIR/db`` already holds a database);
2. ``python -m snake_rl.train +experiment=EXPERIMENT env.database=OUT_DIR/db train.episodes=E``
   into ``OUT_DIR/run`` (plus ``--train-override``s);
3. ``python -m snake_rl.evaluation OUT_DIR/run`` on the shipped held-out trajectories
   (``conf/trajectories/heldout.yaml``) on the database's robot: ``OUT_DIR/run/closed_loop.md`` / ``.json``.

Prints the wall and CPU time of every step (the budget: docs/history/2026-12-15-data-driven-realistic-plant.md, "The one-command pipeline").
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch


def main(argv=None) -> None:
    from snake_rl.cli.evaluate import main as evaluate
    from snake_rl.config import compose, register_configs
    from snake_rl.data.build import build_database, default_config
    from snake_rl.data.cache import build_overrides
    from snake_rl.data.storage import is_database_dir
    from snake_rl.training import train

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out", type=Path)
    p.add_argument("--experiment", default="data_driven")
    p.add_argument("--n-trajectories", type=int, default=8)
    p.add_argument("--build-override", action="append", default=[], help="extra key=value of the build")
    p.add_argument("--episodes", type=int, default=3000)
    p.add_argument("--train-override", action="append", default=[], help="extra key=value of the training")
    p.add_argument("--seeds", type=int, default=1, help="tracker-noise draws per held-out trajectory")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    times = {}

    def step(name, fn):
        wall, cpu = time.perf_counter(), time.process_time()
        out = fn()
        times[name] = {"wall_s": time.perf_counter() - wall, "cpu_s": time.process_time() - cpu}
        print(f"[{name}] {times[name]['wall_s']:.0f} s wall, {times[name]['cpu_s']:.0f} s CPU", flush=True)
        return out

    register_configs()
    db = args.out / "db"
    env_cfg = compose([f"+experiment={args.experiment}"]).env
    if not is_database_dir(db):
        cfg = default_config(
            [
                f"out={db}",
                f"n_trajectories={args.n_trajectories}",
                *build_overrides(env_cfg.build_overrides),
                "progress=false",
                *args.build_override,
            ]
        )
        step("build", lambda: build_database(cfg))
    run = args.out / "run"
    tcfg = compose(
        [
            f"+experiment={args.experiment}",
            f"env.database={db}",
            f"train.episodes={args.episodes}",
            f"train.eval_at=[{args.episodes}]",
            "train.progress=false",
            *args.train_override,
        ]
    )
    step("train", lambda: train(tcfg, str(run)))
    step("evaluate", lambda: evaluate([str(run), "--seeds", str(args.seeds), "--threads", str(args.threads)]))
    (args.out / "pipeline_times.json").write_text(json.dumps(times, indent=2))
    total = sum(t["wall_s"] for t in times.values())
    print(f"pipeline: {total:.0f} s wall in all; {run / 'closed_loop.md'}")


if __name__ == "__main__":
    main()
