#!/usr/bin/env python
"""Print the numbers quoted in ``docs/environment.md`` about the snake-arm env defaults.

1. gravity torque bounds (``gravity_torque_bound``) against ``tau_max`` for 2 and 10 links;
2. the integration error of one 0.05 s control step for several ``substeps`` (float32 RK4)
   against a 200-substep float64 RK4 reference, from random states and torques;
3. the joint speeds the default 2-link arm reaches in 200 steps under a zero action, the
   training's exploration noises around a zero actor (OU, Gaussian) and a uniform random
   policy, undisturbed and with the paper's constant 1 N m disturbance;
4. the energy drift of 0.5 s without torque or damping through ``SnakeEnv``.

    python scripts/env_numbers.py              # about a minute on one free core
    python scripts/env_numbers.py --batch 256  # more samples
    python scripts/env_numbers.py --speeds-only --damping 0.05   # the speed table with damping
"""

from __future__ import annotations

import argparse

import torch
from tensordict import TensorDict

from snake_rl.dynamics import SnakeDynamics, SnakeParams
from snake_rl.envs import SnakeArmConfig, SnakeEnv, gravity_torque_bound


def torque_margins() -> None:
    for n in (2, 10):
        cfg = SnakeArmConfig(n_links=n)
        bound = gravity_torque_bound(cfg.params())
        worst = max(bound)
        print(
            f"n_links={n}: max gravity torque {worst:.3f} N m (per coordinate {[round(b, 3) for b in bound]}); "
            f"+ 1 N m disturbance = {worst + 1:.3f} vs tau_max {cfg.tau_max[0]}"
        )


def substep_accuracy(batch: int) -> None:
    p = SnakeParams(n_links=2)
    g = torch.Generator().manual_seed(0)
    print("one control step (dt 0.05 s), errors vs a 200-substep float64 reference (max over coordinates):")
    for vmax in (0.0, 2.0, 10.0):
        q = torch.rand(batch, 4, generator=g, dtype=torch.float64) * 2 - 1
        qd = (torch.rand(batch, 4, generator=g, dtype=torch.float64) * 2 - 1) * vmax
        tau = (torch.rand(batch, 4, generator=g, dtype=torch.float64) * 2 - 1) * 5
        ref_q, ref_qd = SnakeDynamics(p, dtype=torch.float64, substeps=200).step(q, qd, tau, 0.05)
        for s in (5, 10, 20):
            q1, qd1 = SnakeDynamics(p, dtype=torch.float32, substeps=s).step(q.float(), qd.float(), tau.float(), 0.05)
            eq = (q1.double() - ref_q).abs().amax(-1)
            eqd = (qd1.double() - ref_qd).abs().amax(-1)
            print(
                f"  |qd0| <= {vmax:4.1f}, |tau| <= 5, substeps {s:2d}: q err median {eq.median():.1e} p99 "
                f"{eq.quantile(0.99):.1e} rad; qd err median {eqd.median():.1e} p99 {eqd.quantile(0.99):.1e} rad/s"
            )


def speeds(batch: int, damping: float) -> None:
    def zero(td):
        return td.set("action", torch.zeros(*td.batch_size, 4))

    def gaussian(td):  # TD3's exploration (sigma 0.5 N m, conf/agent/td3.yaml) around a zero actor
        return td.set("action", (0.5 * torch.randn(*td.batch_size, 4)).clamp(-5, 5))

    class OU:  # DDPG's exploration in conf/agent/ddpg.yaml (theta 0.15, sigma 0.3, dt 0.05), zero actor
        def __init__(self, theta=0.15, sigma=0.3, dt=0.05):
            self.theta, self.sigma, self.dt, self.x = theta, sigma, dt, None

        def __call__(self, td):
            if self.x is None:
                self.x = torch.zeros(*td.batch_size, 4)
            self.x = self.x - self.theta * self.x * self.dt + self.sigma * self.dt**0.5 * torch.randn_like(self.x)
            return td.set("action", self.x.clamp(-5, 5))

    print(
        f"max |qd| reached in 200 steps (default 2-link env, damping {damping}, qd_max lifted to 1e6, "
        f"{batch} episodes):"
    )
    policies = (
        ("zero action", lambda: zero),
        ("OU(0.15, 0.3, 0.05) noise", OU),
        ("gaussian 0.5 N m noise", lambda: gaussian),
        ("uniform random action", lambda: None),
    )
    for name, make_policy in policies:
        for dist in ("none", "constant"):
            env = SnakeEnv(batch_size=[batch], seed=0, qd_max=1e6, disturbance=dist, damping=damping)
            torch.manual_seed(0)
            td = env.rollout(200, make_policy(), break_when_any_done=False)
            m = td["next", "qd"].abs().amax(-1)
            over = {th: (m > th).any(-1).float().mean().item() for th in (50, 100, 1000)}
            hit = (m > 100).any(-1)
            first = (m > 100).float().argmax(-1)[hit].float().median().item() + 1 if hit.any() else float("nan")
            print(
                f"  {name:26s} disturbance={dist:8s}: episodes over 50 / 100 / 1000 rad/s: "
                f"{over[50]:.2f} / {over[100]:.2f} / {over[1000]:.2f}; median step of the first |qd| > 100: {first:.0f}"
            )


def energy_drift() -> None:
    for g in (0.0, 9.81):
        env = SnakeEnv(
            batch_size=[4], seed=3, gravity=g, init_qd_range=(-2.0, 2.0), max_steps=None, dtype=torch.float64
        )
        td = env.reset()
        e0 = env.dynamics.energy(td["q"], td["qd"])
        scale = e0.abs() + env.dynamics.energy(td["q"], torch.zeros_like(td["qd"])).abs() + 1e-3
        for _ in range(10):
            out = env.step(TensorDict({"action": torch.zeros(4, 4, dtype=torch.float64)}, batch_size=[4]))["next"]
        drift = ((env.dynamics.energy(out["q"], out["qd"]) - e0).abs() / scale).max().item()
        print(f"energy drift over 0.5 s, zero torque, gravity {g}: {drift:.1e} (relative)")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch", type=int, default=64, help="episodes / samples per case")
    ap.add_argument("--damping", type=float, default=0.0, help="joint damping of the speed table (N m s/rad)")
    ap.add_argument("--speeds-only", action="store_true", help="only the speed table")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    if not args.speeds_only:
        torque_margins()
        substep_accuracy(max(args.batch, 256))
    speeds(args.batch, args.damping)
    if not args.speeds_only:
        energy_drift()


if __name__ == "__main__":
    main()
