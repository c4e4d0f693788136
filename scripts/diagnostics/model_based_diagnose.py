"""Diagnose a model-based DDPG run iteration by iteration (what docs/training.md's
"Model-based: what makes it learnable" measured).

    python scripts/diagnostics/model_based_diagnose.py --iterations 12 [hydra overrides ...]
    python scripts/diagnostics/model_based_diagnose.py --iterations 12 agent.actor_lr=1e-4

Runs the Trainer's iterations (``+experiment=model_based`` plus the overrides; :func:`iteration` repeats
the steps of the Trainer's own through its public parts) and prints per iteration: the exploring episodes' mean reward, the critic's Q(s0, mu(s0)) (reward units) against
Q(s0, a0) of the action taken, the discounted Monte-Carlo return of the exploring episode from s0 (truncated at 200 steps), the
fraction of saturated actor outputs (|a| > 0.95 tau_max) on the collected states, the mean |qd|
of the observations, and every ``--eval-every`` iterations the greedy evaluation reward and final |q|.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import torch

from snake_rl.config import compose
from snake_rl.tasks import eval_seed, get_task
from snake_rl.training.loop import Trainer


def discounted_return(reward: torch.Tensor, gamma: float) -> torch.Tensor:
    """[B, T] rewards -> [B] discounted sums from step 0."""
    w = gamma ** torch.arange(reward.shape[-1], dtype=reward.dtype)
    return (reward * w).sum(-1)


def iteration(tr: Trainer, it) -> object:
    """One online iteration as the Trainer runs it (:meth:`Trainer.learn_from` on the next batch),
    without its metrics rows; returns the collected batch."""
    batch = next(it)
    tr.learn_from(batch)
    return batch


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--iterations", type=int, default=12)
    p.add_argument("--eval-every", type=int, default=3)
    p.add_argument("--experiment", default="model_based")
    p.add_argument("overrides", nargs="*")
    a = p.parse_args()
    torch.set_num_threads(1)
    cfg = compose(
        [f"+experiment={a.experiment}", "train.progress=false", "train.plots=false", "train.eval_at=[]", *a.overrides]
    )
    tr = Trainer(cfg, tempfile.mkdtemp(prefix="mbdiag_"))
    tr.setup()
    it = iter(tr.collector)
    gamma, tmax = float(cfg.agent.gamma), float(cfg.env.tau_max)
    print(
        f"{'it':>3} {'upd':>6} {'ep_rew':>9} {'Q0':>9} {'Qa0':>9} {'MC0':>9} {'sat':>5} {'|qd|':>6} {'eval':>9} {'fin_q':>6} {'s':>5}"
    )
    tic = time.time()
    for i in range(1, a.iterations + 1):
        tr.state.iteration = i
        batch = iteration(tr, it)
        r = batch.get(("next", "reward")).squeeze(-1)
        mc = discounted_return(r, gamma).mean()
        q0 = tr.agent.q_value(batch[:, 0]).mean()
        with torch.no_grad():
            td0 = tr.agent.critic(batch[:, 0].select("observation", "action").clone())
        qa0 = td0.get("state_action_value").mean() / float(cfg.agent.reward_scale)
        with torch.no_grad():
            act = tr.agent.actor(batch.select("observation").clone()).get("action")
        sat = (act.abs() > 0.95 * tmax).float().mean()
        qd = batch.get("qd").abs().mean()
        ev = ""
        if i % a.eval_every == 0 or i == a.iterations:
            m = get_task(cfg.env.kind).evaluate(tr.agent.actor, cfg, tr.device, eval_seed(cfg))
            ev = f"{m['eval_reward']:9.1f} {m['final_q']:6.3f}"
        print(
            f"{i:3d} {tr.agent.n_updates:6d} {r.sum(-1).mean():9.1f} {q0:9.1f} {qa0:9.1f} {mc:9.1f} {sat:5.2f} {qd:6.2f} "
            f"{ev:>16} {time.time() - tic:5.0f}",
            flush=True,
        )
    tr.collector.shutdown()


if __name__ == "__main__":
    main()
