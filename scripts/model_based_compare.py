"""The trained actor of a model-based run against the PD + gravity baseline on the same starts.

    python scripts/model_based_compare.py outputs/results/model_based [--starts 256 --seed 7]

Loads the run's composed config (``RUN_DIR/.hydra/config.yaml``) and its last checkpoint's actor,
draws ``--starts`` initial states from the run's env config (seed ``--seed``, apart from the
training and evaluation streams), runs one greedy episode of the actor and one of the PD + gravity
controller of ``scripts/model_based_baseline.py`` (kp, kd there) from exactly those states in the
run's env (same physics, disturbance, substeps), and prints for both the episode reward (mean,
median), the final wrapped |q| and |qd| (mean) and the fraction of starts within
``--tol`` rad at the end.
"""

from __future__ import annotations

import argparse
import os
import sys

import torch
from omegaconf import OmegaConf
from torchrl.envs.utils import ExplorationType, set_exploration_type

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from model_based_baseline import KD, KP, pd_gravity_episode  # noqa: E402

from snake_rl.agents import Agent  # noqa: E402
from snake_rl.envs.core import SnakeArmCore, wrap_angle  # noqa: E402
from snake_rl.training.checkpoint import checkpoint_path, load  # noqa: E402
from snake_rl.training.envs import make_env, sample_time  # noqa: E402


def summary(name: str, reward: torch.Tensor, q: torch.Tensor, qd: torch.Tensor, tol: float) -> str:
    fq = wrap_angle(q).norm(dim=-1)
    return (f"{name:>10}: episode reward mean {reward.mean():.1f} median {reward.median():.1f}, "
            f"final |q| mean {fq.mean():.4f} rad, final |qd| mean {qd.norm(dim=-1).mean():.4f} rad/s, "
            f"within {tol} rad at the end {(fq < tol).float().mean():.2f}")


@torch.no_grad()
def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir")
    p.add_argument("--starts", type=int, default=256)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--tol", type=float, default=0.05)
    a = p.parse_args()
    torch.set_num_threads(1)
    cfg = OmegaConf.load(os.path.join(a.run_dir, ".hydra", "config.yaml"))
    env = make_env(cfg, a.starts, "cpu", a.seed)
    agent = Agent(cfg, int(env.observation_spec["observation"].shape[-1]), env.action_spec_unbatched,
                  dt=sample_time(cfg.env))
    agent.load_state_dict(load(checkpoint_path(a.run_dir))["agent"])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.rollout(int(cfg.env.max_steps), agent.actor, break_when_any_done=False, auto_reset=True)
    if td["next", "done"][:, :-1].any():
        raise RuntimeError("an actor episode ended early (diverged); this comparison assumes full episodes")
    q0, qd0 = td["q"][:, 0], td["qd"][:, 0]
    core = SnakeArmCore(env.base_env.config, a.starts)
    core.reset(q=q0, qd=qd0)
    pd = pd_gravity_episode(core, KP, KD)
    print(f"{a.run_dir}: {a.starts} starts (seed {a.seed}), disturbance {cfg.env.disturbance}")
    print(summary("actor", td["next", "reward"].squeeze(-1).sum(-1), td["next", "q"][:, -1], td["next", "qd"][:, -1], a.tol))
    print(summary("pd_gravity", pd["reward"], core.q, core.qd, a.tol))


if __name__ == "__main__":
    main()
