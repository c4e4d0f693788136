"""The observation statistics behind ``env.obs_q_scale`` / ``env.obs_qd_scale`` (a fixed ObservationNorm).

    python scripts/diagnostics/obs_scale_stats.py [--experiment model_based] [--starts 256] [--seed 0]

Rolls PD + gravity (the classical baseline, no learning) for one episode from ``--starts`` random
starts of the experiment's training distribution and prints the standard deviation of q and qd over
every state visited: the scale of the states a controller that solves the task passes through,
which is what an ``ObservationNorm`` fitted on such data (``init_stats``) would divide by.
"""

from __future__ import annotations

import argparse

from torchrl.envs import InitTracker, TransformedEnv

from snake_rl.config import compose
from snake_rl.evaluation.rollouts import greedy_rollout
from snake_rl.tasks import get_task
from snake_rl.tasks.snake_arm import pd_gravity_policy


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--experiment", default="model_based")
    p.add_argument("--starts", type=int, default=256)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    cfg = compose([f"+experiment={a.experiment}"])
    task = get_task(cfg.env.kind)
    env = TransformedEnv(task.make_env(cfg.env, a.starts, "cpu", a.seed), InitTracker())
    td = greedy_rollout(env, pd_gravity_policy(cfg), task.episode_steps(cfg.env))
    q, qd = td["next", "q"], td["next", "qd"]
    print(
        f"{a.experiment}: PD + gravity, {a.starts} starts (seed {a.seed}), {q.shape[-2]} steps: "
        f"std q {q.std().item():.4f} rad, std qd {qd.std().item():.4f} rad/s "
        f"(mean abs q {q.abs().mean().item():.4f}, qd {qd.abs().mean().item():.4f})"
    )


if __name__ == "__main__":
    main()
