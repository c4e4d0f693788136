"""Why a model-based DDPG actor ends off the target: its closed-loop end state and what its critic says there.

    python scripts/diagnostics/model_based_precision.py RUN_DIR [--starts 256] [--start-seed 7] [--steps 400]

Runs the run's greedy actor (``last`` checkpoint) for ``--steps`` steps (twice the episode, so the
end state is the closed loop's rest point, not a transient) from the comparison starts, and prints:

* the end state: mean |q|, mean |qd|, the fraction within ``train.settle_tol``;
* chatter: mean |a_t - a_{t-1}| over the last 40 steps and the fraction of those steps where
  every coordinate's action change flips sign (a period-2 oscillation);
* holding torque: |mu(s*) - G(q*)| at the end state s* (the nominal model's gravity torque, the
  torque that holds the arm still there), and |mu(0) - G(0)| at the target;
* the critic there (reward units; the first critic of TD3's two): Q(s*, mu(s*)) - Q(0, mu(0)) against the true cost of holding
  the offset, -w_q |q*|^2 / (1 - gamma) (the target's value is 0); and |dQ/da| at s* (near 0: the
  actor sits at the critic's maximum, so the critic, not the actor step, keeps the offset);
* per coordinate: the mean end state q*, the actor's torque at the target mu(0) against G(0), and
  the torque that maximises each critic at the target (``--argmax-steps`` Adam steps on the
  action from mu(0)): where the critics disagree, one critic's error sets the actor's.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

from snake_rl.agents import Agent
from snake_rl.cli.runs import checkpoint_file
from snake_rl.evaluation.rollouts import greedy_rollout
from snake_rl.tasks import get_task
from snake_rl.training import checkpoint as ckpt

CHATTER_STEPS = 40  # the window at the end of the rollout where chatter is measured


def load_agent(run_dir: Path) -> tuple[Agent, object]:
    path = checkpoint_file(run_dir, "last")
    payload = ckpt.load(str(path), kind="last")
    cfg = OmegaConf.create(ckpt.config_of(payload))
    env = get_task(cfg.env.kind).make_env(cfg.env, 1, seed=0)
    agent = Agent(cfg, int(env.observation_spec["observation"].shape[-1]), env.action_spec_unbatched)
    ckpt.load_agent(agent, payload, str(path))
    return agent, cfg


def critic_q(agent: Agent, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """Q(s, a) of the (first) critic in reward units (:meth:`snake_rl.agents.Agent.q`)."""
    return agent.q(TensorDict({"observation": obs, "action": action}, batch_size=obs.shape[:1]))


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir", type=Path)
    p.add_argument("--starts", type=int, default=256)
    p.add_argument("--start-seed", type=int, default=7)
    p.add_argument("--steps", type=int, default=400)
    p.add_argument("--argmax-steps", type=int, default=800)
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    agent, cfg = load_agent(a.run_dir)
    task = get_task(cfg.env.kind)
    cfg.env.max_steps = a.steps
    env = task.make_env(cfg.env, a.starts, seed=a.start_seed)
    td = greedy_rollout(env, agent.actor, a.steps)
    q_end, qd_end = td["next", "q"][:, -1], td["next", "qd"][:, -1]
    act = td["action"][:, -CHATTER_STEPS:]
    da = act.diff(dim=1)
    flips = (da[:, 1:] * da[:, :-1] < 0).all(-1).to(torch.float64).mean()
    dyn = env.core.base_dynamics
    obs_end = td["next", "observation"][:, -1]
    zero = torch.zeros_like(obs_end)
    with torch.no_grad():
        mu_end = agent.actor(TensorDict({"observation": obs_end}, batch_size=[a.starts]))["action"]
        mu_0 = agent.actor(TensorDict({"observation": zero}, batch_size=[a.starts]))["action"]
        hold_end = (mu_end - dyn.gravity(q_end)).norm(dim=-1)
        hold_0 = (mu_0 - dyn.gravity(torch.zeros_like(q_end))).norm(dim=-1)
        dq_critic = critic_q(agent, obs_end, mu_end) - critic_q(agent, zero, mu_0)
    gamma, w_q = float(cfg.agent.gamma), float(cfg.env.w_q)
    dq_true = -w_q * q_end.norm(dim=-1) ** 2 / (1 - gamma)
    a_req = mu_end.clone().requires_grad_(True)
    critic_q(agent, obs_end, a_req).sum().backward()
    grad = a_req.grad.norm(dim=-1)
    tol = float(cfg.train.settle_tol)
    print(f"run {a.run_dir}: {a.starts} starts (seed {a.start_seed}), {a.steps} greedy steps")
    print(
        f"end state: mean |q| {q_end.norm(dim=-1).mean():.4f} rad, mean |qd| {qd_end.norm(dim=-1).mean():.4f} rad/s, "
        f"within {tol} rad: {(q_end.norm(dim=-1) <= tol).double().mean():.2f}"
    )
    print(
        f"chatter (last {CHATTER_STEPS} steps): mean |a_t - a_t-1| {da.norm(dim=-1).mean():.4f} N m, "
        f"period-2 steps {float(flips):.2f}"
    )
    print(f"holding torque error: |mu(s*) - G(q*)| {hold_end.mean():.4f} N m, |mu(0) - G(0)| {hold_0.mean():.4f} N m")
    print(
        f"critic: Q(s*, mu) - Q(0, mu) = {dq_critic.mean():.2f} (true cost of holding the offset "
        f"{dq_true.mean():.2f}), |dQ/da| at s* {grad.mean():.3f} (reward units per N m)"
    )
    fmt = lambda v: "(" + ", ".join(f"{x:+.3f}" for x in v.tolist()) + ")"  # noqa: E731
    print(f"per coordinate: mean q* {fmt(q_end.mean(0))} rad (spread {fmt(q_end.std(0))})")
    print(f"  mu(0) {fmt(mu_0[0])} N m, G(0) {fmt(dyn.gravity(torch.zeros_like(q_end[:1]))[0])} N m")
    for k, a_max in enumerate(critic_argmaxes(agent, zero[:1], mu_0[:1], a.argmax_steps)):
        print(f"  argmax_a Q_{k}(0, a) {fmt(a_max)} N m")


def critic_argmaxes(agent: Agent, obs: torch.Tensor, start: torch.Tensor, steps: int) -> list[torch.Tensor]:
    """The action that maximises each critic at ``obs`` (one row): Adam ascent from ``start``, clamped to the bounds."""
    loss = agent.loss
    params = loss.qvalue_network_params.unbind(0) if hasattr(loss, "qvalue_network_params") else [None]
    low, high = agent.action_spec.space.low, agent.action_spec.space.high
    out = []
    for p in params:
        act = start.detach().clone().requires_grad_(True)
        opt = torch.optim.Adam([act], lr=0.01)
        for _ in range(steps):
            td = TensorDict({"observation": obs, "action": act}, batch_size=obs.shape[:1])
            if p is None:
                q = agent.critic(td)["state_action_value"]
            else:
                with p.to_module(agent.critic):
                    q = agent.critic(td)["state_action_value"]
            opt.zero_grad()
            (-q.sum()).backward()
            opt.step()
            with torch.no_grad():
                act.copy_(torch.maximum(torch.minimum(act, high), low))
        out.append(act.detach()[0])
    return out


if __name__ == "__main__":
    main()
