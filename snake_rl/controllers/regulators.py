"""Classical set-point regulators of the model-based task, as ``nn.Module`` s on ``(q, qd)``.

Both know only a *nominal* model (``dynamics``: a :class:`~snake_rl.dynamics.SnakeDynamics`) and
saturate at ``tau_max``. Their default gains are the ones measured best for the geared-joint
2-link arm of ``conf/env/snake_arm.yaml`` (how: ``docs/evaluation.md``, "Baselines").
"""

from __future__ import annotations

import torch
from torch import nn

from snake_rl.dynamics import wrap_angle

#: PD + gravity gains (N m / rad, N m s / rad), hand-tuned for the geared-joint arm.
PD_KP, PD_KD = 8.0, 1.5
#: Computed-torque gains (1/s^2, 1/s): critically damped at 5 rad/s, the best of a measured grid.
CT_KP, CT_KD = 25.0, 10.0


class PDGravity(nn.Module):
    """``tau = clip(G_nominal(q) - kp wrap(q - q_target) - kd qd, +-tau_max)``: PD with the nominal
    model's gravity torque."""

    def __init__(self, dynamics, q_target, tau_max: torch.Tensor, kp: float = PD_KP, kd: float = PD_KD) -> None:
        super().__init__()
        self.dynamics, self.kp, self.kd = dynamics, float(kp), float(kd)
        self.register_buffer("tau_max", torch.as_tensor(tau_max).clone())
        # a float, per-coordinate values or per-row targets (broadcast against q)
        self.register_buffer("q_target", torch.as_tensor(q_target, dtype=self.tau_max.dtype).clone())

    def _clip(self, tau: torch.Tensor) -> torch.Tensor:
        return torch.maximum(torch.minimum(tau, self.tau_max), -self.tau_max)

    def forward(self, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        return self._clip(self.dynamics.gravity(q) - self.kp * wrap_angle(q - self.q_target) - self.kd * qd)


class ComputedTorqueRegulator(PDGravity):
    """``tau = clip(H(q) v + C(q, qd) qd + G(q) + D qd, +-tau_max)`` with ``v = -kp wrap(q - q_target)
    - kd qd`` of the *nominal* model (its inverse dynamics at qdd = v): with the exact model and no
    saturation the error obeys e'' + kd e' + kp e = 0. Gains in 1/s^2 and 1/s."""

    def __init__(self, dynamics, q_target, tau_max: torch.Tensor, kp: float = CT_KP, kd: float = CT_KD) -> None:
        super().__init__(dynamics, q_target, tau_max, kp, kd)

    def forward(self, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        v = -self.kp * wrap_angle(q - self.q_target) - self.kd * qd
        return self._clip(self.dynamics.inverse_dynamics(q, qd, v))


__all__ = ["PDGravity", "ComputedTorqueRegulator", "PD_KP", "PD_KD", "CT_KP", "CT_KD"]
