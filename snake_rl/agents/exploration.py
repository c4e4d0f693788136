"""Exploration modules: TorchRL's Ornstein-Uhlenbeck process or additive Gaussian noise.

``ou`` (default): :class:`torchrl.modules.OrnsteinUhlenbeckProcessModule` with MATLAB's DDPG
defaults, mean attraction ``theta`` 0.15 and ``sigma`` 0.3 in action units, ``dt`` the env's sample
time (MATLAB: the agent's sample time), and annealing set explicitly (``eps_init``/``eps_end``/
``annealing_steps``; by default eps stays 1: no annealing, as MATLAB's StandardDeviationDecayRate
0). The noise state lives in the tensordict and resets wherever the env's ``InitTracker`` marks
``is_init`` (every episode start). ``gaussian``: :class:`AdditiveGaussianModule`, sigma annealed
linearly from ``gauss_sigma_init`` to ``gauss_sigma_end`` over ``gauss_annealing_steps`` frames.
Both project the noisy action back into the action spec (``safe``). ``none``: no module.
Call ``module.step(frames)`` after each collected batch to advance the annealing.
"""

from __future__ import annotations

from typing import Optional

import torch
from torchrl.data import TensorSpec
from torchrl.modules import AdditiveGaussianModule, OrnsteinUhlenbeckProcessModule


def make_exploration(
    agent_cfg, action_spec: TensorSpec, dt: Optional[float] = None, device: torch.device | str = "cpu"
):
    """The exploration module of ``agent_cfg.exploration`` for the unbatched ``action_spec`` (or None)."""
    kind = agent_cfg.exploration
    if kind == "none":
        return None
    if kind == "ou":
        ou_dt = agent_cfg.ou_dt if agent_cfg.ou_dt is not None else (dt if dt is not None else 1.0)
        return OrnsteinUhlenbeckProcessModule(
            spec=action_spec,
            eps_init=float(agent_cfg.ou_eps_init),
            eps_end=float(agent_cfg.ou_eps_end),
            annealing_num_steps=int(agent_cfg.ou_annealing_steps),
            theta=float(agent_cfg.ou_theta),
            mu=float(agent_cfg.ou_mu),
            sigma=float(agent_cfg.ou_sigma),
            dt=float(ou_dt),
            safe=True,
            device=device,
        )
    if kind == "gaussian":
        return AdditiveGaussianModule(
            spec=action_spec,
            sigma_init=float(agent_cfg.gauss_sigma_init),
            sigma_end=float(agent_cfg.gauss_sigma_end),
            annealing_num_steps=int(agent_cfg.gauss_annealing_steps),
            safe=True,
            device=device,
        )
    raise ValueError(f"agent.exploration must be one of ('ou', 'gaussian', 'none'), got {kind!r}")
