"""Sanity check of the training framework on a task DDPG is known to solve: Gymnasium's
Pendulum-v1 (200 steps of 0.05 s, torque in [-2, 2]), plugged in as an env kind through the
registries of ``snake_rl.training`` and trained by the same Trainer, agent, collector and buffer
as the snake runs (the paper's networks and DDPG settings, MATLAB's OU noise).

    python scripts/train_sanity_pendulum.py --iterations 10 --out /tmp/pendulum

prints the median episode reward of every iteration (untrained: iteration 1) and writes the
usual run outputs (metrics.csv, eval.csv, figures) to ``--out``.
"""

from __future__ import annotations

import argparse
import statistics

from omegaconf import OmegaConf
from torchrl.envs import GymEnv, SerialEnv

from snake_rl.config import compose, to_container
from snake_rl.evaluation.rollouts import first_episode_rewards, greedy_rollout
from snake_rl.tasks import TASKS, Task
from snake_rl.training import Trainer
from snake_rl.training.logging import read_csv

KIND = "gym_pendulum"


class PendulumTask(Task):
    """Gymnasium's Pendulum-v1 as a task (an untyped env config: ``kind``, ``max_steps``, ``dt``)."""

    name, schema = KIND, dict
    score_key, higher_is_better, baseline_name = "eval_reward", True, "none"

    def make_env(self, env_cfg, batch_size, device="cpu", seed=None):
        env = SerialEnv(batch_size, lambda: GymEnv("Pendulum-v1", device=device))
        if seed is not None:
            env.set_seed(seed)
        return env

    def episode_steps(self, env_cfg):
        return int(env_cfg.max_steps)

    def sample_time(self, env_cfg):
        return float(env_cfg.dt)

    def evaluate(self, actor, cfg, device, seed, episode=None, run_dir=None):
        env = self.make_env(cfg.env, cfg.train.eval_envs, device, seed)
        ep, _ = first_episode_rewards(greedy_rollout(env, actor, self.episode_steps(cfg.env)))
        env.close()
        return {"eval_reward": float(ep.mean()), "eval_reward_median": float(ep.median())}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=10, help="training iterations (one episode per env each)")
    p.add_argument("--num-envs", type=int, default=8)
    p.add_argument("--updates", type=int, default=1600, help="gradient updates per iteration")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="/tmp/pendulum_sanity")
    a = p.parse_args()
    TASKS[KIND] = PendulumTask()  # a task outside the package, for this script only
    base = compose(
        [
            f"seed={a.seed}",
            f"train.num_envs={a.num_envs}",
            f"train.episodes={a.iterations * a.num_envs}",
            f"train.updates_per_batch={a.updates}",
            "train.warmup_frames=1000",
            "train.eval_at=[0]",
            "train.eval_envs=8",
            "train.checkpoint_every=0",
            "train.progress=false",
            "run_name=pendulum",
        ]
    )
    cfg = OmegaConf.create(to_container(base))  # untyped copy: the env node gets another kind
    cfg.env = {"kind": KIND, "max_steps": 200, "dt": 0.05}
    summary = Trainer(cfg, a.out).run()
    rows = read_csv(f"{a.out}/metrics.csv")
    for it in sorted({int(r["iteration"]) for r in rows}):
        rewards = [r["episode_reward"] for r in rows if int(r["iteration"]) == it]
        print(f"iteration {it}: median episode reward {statistics.median(rewards):.1f}")
    print("evaluations:", read_csv(f"{a.out}/eval.csv"))
    print("wall time", round(summary["wall_time"], 1), "s")


if __name__ == "__main__":
    main()
