"""Baseline for the model-based experiment: a hand-tuned PD controller with gravity compensation,
``tau = clip(G(q) - kp * wrap(q - q_target) - kd * qd, +-tau_max)``, run in the same
:class:`~snake_rl.envs.core.SnakeArmCore` task as DDPG (same physics, starts, reward, 200 steps).

    python scripts/model_based_baseline.py                        # the experiment's physics
    python scripts/model_based_baseline.py --disturbance constant # the disturbed run (1 N m)

prints the mean / median episode reward, the fraction of diverged episodes and the median final
|q| (wrapped) over ``--episodes`` random starts. The controller knows the arm's gravity model but
not the disturbance (no integral action, so a constant disturbance leaves an offset of about
disturbance / kp). The defaults of the physics options are those of
``conf/experiment/model_based.yaml``; the paper's computed-torque / LQR baselines are in
``snake_rl.controllers`` (tracking task); this is the regulation counterpart for Section 3.
"""

from __future__ import annotations

import argparse

import torch

from snake_rl.controllers.regulators import PD_KD as KD
from snake_rl.controllers.regulators import PD_KP as KP
from snake_rl.controllers.regulators import PDGravity
from snake_rl.dynamics import wrap_angle
from snake_rl.envs.config import GEARED_JOINTS, SnakeArmConfig
from snake_rl.envs.core import SnakeArmCore


def pd_gravity_episode(core: SnakeArmCore, kp: float, kd: float) -> dict[str, torch.Tensor]:
    """Run one episode on every row of ``core`` (already reset) under
    :class:`~snake_rl.controllers.regulators.PDGravity` with the plant's own model; returns
    per-row reward sums, diverged flags and final wrapped |q - q_target|."""
    pd = PDGravity(core.dynamics, core.q_target, core.tau_max, kp, kd)
    total = torch.zeros(core.batch, dtype=core.dtype)
    diverged = torch.zeros(core.batch, dtype=torch.bool)
    for _ in range(core.config.max_steps):
        out = core.step(pd(core.q, core.qd))
        alive = ~diverged
        total = total + torch.where(alive, out["reward"], torch.zeros_like(total))
        diverged = diverged | out["terminated"]
    final_q = wrap_angle(core.q - core.q_target).norm(dim=-1)
    return {"reward": total, "diverged": diverged, "final_q": final_q}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--kp", type=float, default=KP)
    p.add_argument("--kd", type=float, default=KD)
    p.add_argument("--armature", type=float, default=GEARED_JOINTS["armature"], help="kg m^2 (the geared joints')")
    p.add_argument("--damping", type=float, default=GEARED_JOINTS["damping"], help="N m s/rad (the geared joints')")
    p.add_argument("--init-q", type=float, default=1.0, help="initial q uniform in [-x, x] rad")
    p.add_argument("--disturbance", default="none", choices=["none", "constant"])
    p.add_argument("--episodes", type=int, default=64)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--zero", action="store_true", help="also print the zero-torque episode reward")
    a = p.parse_args()
    torch.set_num_threads(1)
    cfg = SnakeArmConfig(
        armature=a.armature,
        damping=a.damping,
        substeps=10,
        wrap_angles=True,
        disturbance=a.disturbance,
        init_q_range=(-a.init_q, a.init_q),
    )
    runs = [("pd_gravity", a.kp, a.kd)] + ([("zero_torque", None, None)] if a.zero else [])
    for name, kp, kd in runs:
        core = SnakeArmCore(cfg, a.episodes, seed=a.seed)
        if kp is None:  # zero torque: kp = kd = 0 and no gravity compensation
            total = torch.zeros(core.batch)
            div = torch.zeros(core.batch, dtype=torch.bool)
            for _ in range(cfg.max_steps):
                out = core.step(torch.zeros(core.batch, core.n_dof))
                total = total + torch.where(div, torch.zeros_like(total), out["reward"])
                div = div | out["terminated"]
            res = {"reward": total, "diverged": div, "final_q": wrap_angle(core.q).norm(dim=-1)}
        else:
            res = pd_gravity_episode(core, kp, kd)
        r = res["reward"]
        print(
            f"{name} (kp={kp}, kd={kd}) armature={a.armature} damping={a.damping} disturbance={a.disturbance}: "
            f"episode reward mean {r.mean():.1f} median {r.median():.1f}, diverged {res['diverged'].float().mean():.2f}, "
            f"final |q| mean {res['final_q'].mean():.4f} median {res['final_q'].median():.4f} rad over {a.episodes} starts"
        )


if __name__ == "__main__":
    main()
