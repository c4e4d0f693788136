"""Aggregate model-based runs over seeds: the model-based targets (reward, offset, settling, swing), mean +- std.

    python scripts/model_based_seeds.py RUN_DIR [RUN_DIR ...] [--last 300]

Reads each run's ``closed_loop.json`` (written by ``python -m snake_rl.evaluation RUN_DIR
--conditions nominal --starts 256 --start-seed 7``), ``eval.csv`` and ``metrics.csv``, and prints
one row per run and a mean +- std row (population std over the runs):

* on the 256 comparison starts: the greedy episode reward, mean final |q|, the settled fraction
  (within ``train.settle_tol``), and the same for PD + gravity and PID + gravity;
* the swing of the greedy reward over the evaluations of the last ``--last`` episodes,
  (max - min) / |mean| (the target: at most 10 %);
* time to PD level: the training wall time (``metrics.csv``) at the first evaluation whose greedy
  reward reaches the PD + gravity baseline's on the same evaluation starts (``eval.csv``'s starts,
  the run's evaluation seed), or "never".
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf

from snake_rl.tasks import eval_seed, get_task


def read_csv(path: Path) -> list[dict]:
    with open(path) as f:
        return [{k: float(v) for k, v in r.items() if v != ""} for r in csv.DictReader(f)]


def pd_level(run: Path) -> dict:
    """When a run's greedy reward first reached PD + gravity's on the run's evaluation starts:
    ``episode`` (None: never), the training ``wall_s`` and ``cpu_s`` (None where ``metrics.csv`` has
    no ``cpu_time``) and ``frames`` at that episode, and ``pd_reward``."""
    evals, metrics = read_csv(run / "eval.csv"), read_csv(run / "metrics.csv")
    cfg = OmegaConf.load(run / ".hydra" / "config.yaml")
    pd = get_task(cfg.env.kind).baseline_metrics(cfg, torch.device("cpu"), eval_seed(cfg))  # PD + gravity
    hit = next((int(e["episode"]) for e in evals if e["episode"] > 0 and e["eval_reward"] >= pd["eval_reward"]), None)
    m = {int(r["episode"]): r for r in metrics}.get(hit, {})
    return {
        "run": str(run),
        "episode": hit,
        "wall_s": m.get("wall_time"),
        "cpu_s": m.get("cpu_time"),
        "frames": m.get("frames"),
        "pd_reward": pd["eval_reward"],
        "last_episode": int(metrics[-1]["episode"]),
        "run_wall_s": metrics[-1]["wall_time"],
        "run_cpu_s": metrics[-1].get("cpu_time"),
    }


def run_row(run: Path, last: int) -> dict:
    rows = {r["controller"]: r for r in json.loads((run / "closed_loop.json").read_text())}
    evals = read_csv(run / "eval.csv")
    end = max(e["episode"] for e in evals)
    tail = [e["eval_reward"] for e in evals if e["episode"] >= end - last]
    swing = (max(tail) - min(tail)) / abs(float(np.mean(tail)))
    level = pd_level(run)
    hit, t_pd = level["episode"], level["wall_s"]
    return {
        "run": run.name,
        "reward": rows["learned"]["eval_reward"],
        "final_q": rows["learned"]["final_q"],
        "settled": rows["learned"]["settled_frac"],
        "pd": rows["pd_gravity"]["eval_reward"],
        "pid": rows["pid_gravity"]["eval_reward"],
        "swing": swing,
        "pd_episode": hit,
        "t_pd": t_pd,
        "wall": level["run_wall_s"],
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path)
    p.add_argument("--last", type=int, default=300)
    a = p.parse_args()
    torch.set_num_threads(1)
    rows = [run_row(r, a.last) for r in a.runs]
    print(
        "| run | greedy reward | final abs(q) (rad) | settled | PD + gravity | PID + gravity "
        f"| swing, last {a.last} ep. | PD level at episode (wall s) | run wall s |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        t = "never" if r["pd_episode"] is None else f"{int(r['pd_episode'])} ({r['t_pd']:.0f})"
        print(
            f"| {r['run']} | {r['reward']:.1f} | {r['final_q']:.3f} | {r['settled']:.2f} | {r['pd']:.1f} "
            f"| {r['pid']:.1f} | {100 * r['swing']:.0f} % | {t} | {r['wall']:.0f} |"
        )
    if len(rows) > 1:
        ms = {
            k: (np.mean([r[k] for r in rows]), np.std([r[k] for r in rows]))
            for k in ("reward", "final_q", "settled", "pd", "pid", "swing", "wall")
        }
        f = lambda k, fmt: f"{ms[k][0]:{fmt}} ± {ms[k][1]:{fmt}}"  # noqa: E731
        print(
            f"| mean ± std | {f('reward', '.1f')} | {f('final_q', '.3f')} | {f('settled', '.2f')} | "
            f"{f('pd', '.1f')} | {f('pid', '.1f')} | {100 * ms['swing'][0]:.0f} ± {100 * ms['swing'][1]:.0f} % "
            f"| | {f('wall', '.0f')} |"
        )


if __name__ == "__main__":
    main()
