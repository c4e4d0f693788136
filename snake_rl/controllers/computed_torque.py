"""Computed-torque (inverse-dynamics) control with a possibly wrong model.

    v   = qdd_ref + Kd (qd_ref - qd) + Kp (q_ref - q) + Ki I,     I <- I + dt (q_ref - q)
    tau = clamp(H_m(q) v + b_m(q, qd), -tau_max, tau_max)          b_m = C_m qd + G_m (+ D_m qd)

``H_m`` and ``b_m`` come from ``model`` (a ``SnakeDynamics``). With the plant's own model the
closed loop is the linear error system e'' + Kd e' + Kp e (+ Ki int e) = 0 (up to the zero-order
hold of the torque); with a wrong model, e.g. ``wrong_model(params, 1.2)`` (masses and lengths
20 % off), the mismatch acts as a disturbance. Gains are in acceleration units (1/s^2, 1/s, 1/s^3),
the same for every coordinate.
"""

from __future__ import annotations

import dataclasses

import torch

from snake_rl.controllers.base import DEFAULT_DT, DEFAULT_TAU_MAX, Controller, FloatOrSeq, per_joint
from snake_rl.dynamics import SnakeDynamics

#: Default gains: critically damped at omega = 10 rad/s (Kp = omega^2, Kd = 2 omega).
DEFAULT_CT_KP = 100.0
DEFAULT_CT_KD = 20.0


def wrong_model(params, factor: float = 1.2, dtype=torch.float64, device="cpu", **dyn_kw):
    """A ``SnakeDynamics`` built from ``params`` with every link length and mass multiplied by ``factor``."""
    if not factor > 0:
        raise ValueError(f"factor must be > 0, got {factor!r}")
    wrong = dataclasses.replace(
        params, link_length=[a * factor for a in params.lengths], link_mass=[m * factor for m in params.masses]
    )
    return SnakeDynamics(wrong, dtype=dtype, device=device, **dyn_kw)


class ComputedTorque(Controller):
    """Computed-torque controller (module docstring).

    Args:
        model: ``SnakeDynamics`` used for H_m and b_m (the plant's, or a wrong one).
        kp, kd, ki: gains, floats or 2n values (>= 0).
        dt, tau_max: as :class:`~snake_rl.controllers.base.Controller`.
        include_damping: add the model's viscous damping D_m qd to the torque.
    """

    def __init__(
        self,
        model,
        kp: FloatOrSeq = DEFAULT_CT_KP,
        kd: FloatOrSeq = DEFAULT_CT_KD,
        ki: FloatOrSeq = 0.0,
        dt: float = DEFAULT_DT,
        tau_max: FloatOrSeq = DEFAULT_TAU_MAX,
        include_damping: bool = True,
    ) -> None:
        super().__init__(model.n_dof, dt, tau_max, model.dtype, model.device)
        kw = dict(dtype=model.dtype, device=model.device)
        self.model = model
        self.kp, self.kd, self.ki = (
            per_joint(n, v, model.n_dof, **kw) for n, v in (("kp", kp), ("kd", kd), ("ki", ki))
        )
        self.include_damping = include_damping
        self.integral = None

    def reset(self, batch_size: int) -> None:
        super().reset(batch_size)
        self.integral = self._zeros(batch_size, self.n_dof)

    def compute(self, state, reference) -> torch.Tensor:
        q, qd = state["q"], state["qd"]
        e = reference["q_ref"] - q
        v = reference["qdd_ref"] + self.kd * (reference["qd_ref"] - qd) + self.kp * e + self.ki * self.integral
        self.integral = self.integral + self.dt * e
        # H_m v + b_m + D_m qd in one call: the model's inverse dynamics at qdd = v.
        tau = self.model.inverse_dynamics(q, qd, v)
        return tau if self.include_damping else tau - self.model.damping * qd


__all__ = ["ComputedTorque", "wrong_model"]
