"""Tune the PID + gravity baseline of the model-based task on a gain grid.

    python scripts/model_based_pid_grid.py [--starts 64] [--start-seed 7]

Runs :func:`snake_rl.tasks.snake_arm.pid_gravity_policy` for every (kp, kd, ki) of the grid on
the same random starts of ``+experiment=model_based_disturbed`` (the constant 1 N m, where integral
action matters) and of ``+experiment=model_based`` (no disturbance), and prints one Markdown row
per gain triple, best disturbed reward first. The defaults ``PID_KP``, ``PID_KD``, ``PID_KI`` of
:mod:`snake_rl.controllers.regulators` are the first row (``docs/evaluation.md``, "Baselines").
"""

from __future__ import annotations

import argparse
import itertools

import torch

from snake_rl.config import compose
from snake_rl.tasks import TASKS
from snake_rl.tasks.snake_arm import pid_gravity_policy

KP = (4.0, 8.0, 12.0, 16.0)  # N m / rad
KD = (1.5, 3.0, 4.5)  # N m s / rad
KI = (0.0, 1.0, 2.0, 4.0, 8.0)  # N m / (rad s); 0 is PD + gravity with these kp, kd


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--starts", type=int, default=64)
    p.add_argument("--start-seed", type=int, default=7)
    a = p.parse_args()
    torch.set_num_threads(1)
    task = TASKS["snake_arm"]
    cfgs = {
        name: compose([f"+experiment={name}", f"train.eval_envs={a.starts}"])
        for name in ("model_based_disturbed", "model_based")
    }
    rows = []
    for kp, kd, ki in itertools.product(KP, KD, KI):
        m = {
            name: task.evaluate(pid_gravity_policy(cfg, kp, kd, ki), cfg, "cpu", a.start_seed)
            for name, cfg in cfgs.items()
        }
        rows.append((kp, kd, ki, m["model_based_disturbed"], m["model_based"]))
    rows.sort(key=lambda r: -r[3]["eval_reward"])
    print(f"{a.starts} starts, seed {a.start_seed}\n")
    print("| kp | kd | ki | reward, 1 N m | final abs(q), 1 N m | settled, 1 N m | reward, none | final abs(q), none |")
    print("|---|---|---|---|---|---|---|---|")
    for kp, kd, ki, d, n in rows:
        print(
            f"| {kp:g} | {kd:g} | {ki:g} | {d['eval_reward']:.1f} | {d['final_q']:.3f} | {d['settled_frac']:.2f} "
            f"| {n['eval_reward']:.1f} | {n['final_q']:.3f} |"
        )


if __name__ == "__main__":
    main()
