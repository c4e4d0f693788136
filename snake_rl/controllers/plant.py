"""The robot a controller drives: one specific arm, drawn once from a seed, unknown to the controller.

A :class:`Plant` is fully determined by ``(PlantConfig, nominal SnakeParams, seed)``. The
controller keeps the nominal model and nominal kinematics (its IK included) and, through
:func:`~snake_rl.controllers.simulate.closed_loop`, reads only what a real robot gives it:

* joint readings: motor-side encoders, ``read = quantise(theta + o)`` (zero offsets ``o``,
  ``encoder_resolution`` radians per count), ``control_delay`` control periods old, and a velocity
  that is the finite difference of consecutive readings (``velocity="finite_difference"``);
* the tip from an external tracker: ``x_meas(t) = x_tip(t - tracker_latency dt) + N(0, tracker_noise^2)``.

The true arm moves with its own link lengths (nominal + U(+-link_length_error)), masses
(nominal x (1 + U(+-link_mass_error))) and an unknown tip payload (its weight J_tip^T m_p g as a
joint torque; its inertia is neglected), driven by the motor torque clamped at ``tau_max``, with
viscous friction (in the integrated dynamics) and Coulomb + load-dependent friction (an impulse
per step, :mod:`snake_rl.dynamics.friction`). The integrated coordinates ``theta`` are the motor
side; the link angles are

    q_link = theta + b + delta,   delta = -tau_s / K,   b = -(backlash / 2) sign(tau_s)

with ``tau_s`` the torque through the transmission (motor torque + friction - rotor inertia x
acceleration). Both are QUASI-STATIC: a joint spring of 10^3-10^4 N m/rad on links this light
would be a stiff ODE, so the deflection is the static one for the transmitted torque and the
link rests against the gear flank the torque pushes on (it jumps across the dead band when the
torque reverses, and keeps its side while the torque is exactly zero). The dynamics are
evaluated at ``theta`` (the deflection, a few mrad, changes the gravity torques only to second
order), the tip at ``q_link``; the encoders never see ``b`` or ``delta``.

Defaults of :class:`PlantConfig` are the realistic robot (``docs/plant.md``, "Sources");
:meth:`PlantConfig.ideal` switches every effect off, which reproduces the closed loop on the nominal model bit for bit.
The options (:class:`PlantConfig`, :data:`EFFECTS`, :data:`IDEAL_VALUES`, :func:`without`, :func:`only`)
are defined in the torch-free :mod:`snake_rl.controllers.plant_config` and re-exported here.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from typing import Optional

import torch

from snake_rl.controllers.plant_config import (
    ARCMIN,
    DEGREE,
    EFFECTS,
    IDEAL_VALUES,
    VELOCITY_SOURCES,
    PlantConfig,
    only,
    without,
)
from snake_rl.dynamics import SnakeDynamics, SnakeParams
from snake_rl.dynamics.friction import friction_impulse, mass_matrix_and_tip_jacobian
from snake_rl.dynamics.model import step_isolating_failures


def _per_row(configs, key: str, off=0.0) -> list:
    return [off if getattr(c, key) is None else getattr(c, key) for c in configs]


class Plant:
    """One robot (or one per batch row): true parameters drawn from the seed, the loop state, the sensors.

    Args:
        config: a :class:`PlantConfig`, or one per batch row (several robots side by side in one
            batched closed loop, e.g. an error budget or plant seeds; they run the Cholesky dynamics).
        nominal: the nominal :class:`~snake_rl.dynamics.SnakeParams` (what the controller knows).
        seed: an integer (or one per row) that draws the robot's errors (offsets, lengths, masses)
            from one ``torch.Generator``, in that order, always all of them: switching one effect
            off leaves the others' draws alone.
        dtype, device, integrator, substeps: of the true ``SnakeDynamics``.

    Attributes (the robot's truth: for tests and evaluation, never handed to a controller):
        dyn: the true ``SnakeDynamics`` (may be replaced by a wrapper with its interface, e.g. a guard).
        true_params: its ``SnakeParams`` (the first row's with several robots). encoder_offset:
        (R, 2n) rad. payload_mass: (R, 1) kg. R is 1 for one robot, else the batch size.
    """

    def __init__(
        self,
        config,
        nominal: SnakeParams,
        seed=0,
        dtype: torch.dtype = torch.float64,
        device="cpu",
        integrator: str = "rk4",
        substeps: int = 1,
        _dyn: Optional[SnakeDynamics] = None,
    ) -> None:
        configs = [config] if isinstance(config, PlantConfig) else list(config)
        seeds = list(seed) if isinstance(seed, (list, tuple)) else [seed] * len(configs)
        if not configs or len(seeds) != len(configs):
            raise ValueError(f"plant: need one seed per config, got {len(seeds)} seeds for {len(configs)} configs")
        self.configs = [c.validate("plant.") for c in configs]
        self.config, self.seed, self.nominal = configs[0], seed, nominal
        n, nd = nominal.n_links, nominal.n_dof
        self.n_rows, self.n_dof = len(configs), nd
        kw = dict(dtype=dtype, device=device)
        col = lambda key, off=0.0: torch.tensor(_per_row(configs, key, off), **kw).unsqueeze(-1)  # noqa: E731
        if _dyn is not None:  # the ideal plant around an existing model (closed_loop without a plant)
            self.dyn, self.true_params = _dyn, _dyn.params
            self.encoder_offset = torch.zeros(1, nd, **kw)
        else:
            params, offsets = [], []
            for c, s in zip(configs, seeds):
                if isinstance(s, bool) or not isinstance(s, int):
                    raise ValueError(f"plant seed must be an integer, got {s!r}")
                g = torch.Generator().manual_seed(s)
                u_off, u_len, u_mass = (2 * torch.rand(m, generator=g, dtype=torch.float64) - 1 for m in (nd, n, n))
                lengths = [a + c.link_length_error * float(u) for a, u in zip(nominal.lengths, u_len)]
                masses = [m * (1 + c.link_mass_error * float(u)) for m, u in zip(nominal.masses, u_mass)]
                damping = [d + c.viscous_friction for d in nominal.dampings]
                params.append(dataclasses.replace(nominal, link_length=lengths, link_mass=masses, damping=damping))
                offsets.append(c.encoder_offset * u_off)
            self.true_params = params[0]
            self.encoder_offset = torch.stack(offsets).to(**kw)
            if len(params) == 1:
                self.dyn = SnakeDynamics(params[0], integrator=integrator, substeps=substeps, **kw)
            else:  # per-row lengths, masses (scaled) and damping (broadcast by the Cholesky path)
                base = SnakeDynamics(nominal, integrator=integrator, substeps=substeps, algorithm="cholesky", **kw)
                rows = lambda name: torch.tensor([getattr(p, name) for p in params], **kw)  # noqa: E731
                self.dyn = base.scaled(rows("lengths") / base.lengths, rows("masses") / base.masses)
                self.dyn.damping = rows("dampings")
        self.payload_mass = col("payload_mass")
        self._compliance = torch.tensor(
            [0.0 if c.joint_stiffness is None else 1.0 / c.joint_stiffness for c in configs], **kw
        ).unsqueeze(-1)
        self._half_backlash = 0.5 * col("backlash")
        self._coulomb, self._load, self._viscous = (
            col("coulomb_friction"),
            col("load_friction"),
            col("viscous_friction"),
        )
        self._tau_max = col("tau_max", math.inf)
        self._res = col("encoder_resolution")
        self._noise = col("tracker_noise")
        self._delay = [c.control_delay for c in configs]
        self._latency = [c.tracker_latency for c in configs]
        self._true_velocity = torch.tensor([c.velocity == "true" for c in configs], device=device).unsqueeze(-1)
        self._sweeps = max(c.friction_sweeps for c in configs)
        on = lambda key: any(getattr(c, key) not in (0, 0.0, None) for c in configs)  # noqa: E731
        self._on = {
            k: on(k)
            for k in (
                "encoder_offset",
                "payload_mass",
                "joint_stiffness",
                "backlash",
                "coulomb_friction",
                "load_friction",
                "tau_max",
                "encoder_resolution",
                "tracker_noise",
            )
        }
        self._on["dry"] = self._on["coulomb_friction"] or self._on["load_friction"]
        self._on["transmission"] = self._on["joint_stiffness"] or self._on["backlash"]
        self._on["fd_velocity"] = any(c.velocity == "finite_difference" for c in configs)
        self.q = self.qd = self.q_link = None

    @classmethod
    def around(cls, dyn: SnakeDynamics) -> Plant:
        """The ideal plant whose truth is ``dyn`` itself (possibly ``scaled`` per row)."""
        return cls(PlantConfig.ideal(), dyn.params, None, dtype=dyn.dtype, device=dyn.device, _dyn=dyn)

    def true_parameters(self) -> list:
        """The truth of every robot (one dict per row, JSON-ready): lengths, masses, damping, offsets, payload."""
        L, M = self.dyn.lengths.expand(self.n_rows, -1), self.dyn.masses.expand(self.n_rows, -1)
        D = self.dyn.damping.expand(self.n_rows, -1)
        off = self.encoder_offset.expand(self.n_rows, -1)
        return [
            {
                "link_length": L[i].tolist(),
                "link_mass": M[i].tolist(),
                "damping": D[i].tolist(),
                "encoder_offset": off[i].tolist(),
                "payload_mass": float(self.payload_mass[i]),
            }
            for i in range(self.n_rows)
        ]

    # ------------------------------------------------------------------ state
    def reset(self, q_read: torch.Tensor, dt: float) -> None:
        """Start at rest where the encoders read ``q_read`` (B, 2n), holding the posture (static load);
        ``dt`` is the control period (of the finite-difference velocity)."""
        if self.n_rows not in (1, q_read.shape[0]):
            raise ValueError(f"plant has {self.n_rows} robots (one per row) for a batch of {q_read.shape[0]}")
        self._dt = float(dt)
        self.q = q_read - self.encoder_offset if self._on["encoder_offset"] else q_read
        self.qd = torch.zeros_like(self.q)
        self._p = None  # friction impulse (warm start)
        self._b = torch.zeros_like(self.q)
        self.tau_s = None
        if self._on["transmission"]:
            self.tau_s = self.dyn.gravity(self.q) - self._payload_torque(self.q)  # holding torque: G + m_p g J_y
        self.q_link = self._link(self.q, self.tau_s)
        self._tip = None
        self._hist = deque([(self._read(self.q), self.qd)], maxlen=max(self._delay) + 2)  # (reading, true qd)
        self._tips = deque([self.tip_position()], maxlen=max(self._latency) + 1) if max(self._latency) else None

    def _read(self, q: torch.Tensor) -> torch.Tensor:
        r = q + self.encoder_offset if self._on["encoder_offset"] else q
        if self._on["encoder_resolution"]:
            res = self._res
            r = torch.where(res > 0, torch.round(r / torch.where(res > 0, res, 1.0)) * res, r)
        return r

    def _payload_torque(self, q: torch.Tensor, jac: Optional[torch.Tensor] = None) -> torch.Tensor:
        """J_tip^T (0, -m_p g, 0): the payload's weight as joint torques."""
        if not self._on["payload_mass"]:
            return torch.zeros_like(q)
        jac = self.dyn.tip_jacobian(q) if jac is None else jac
        return -self.payload_mass * self.true_params.gravity * jac[..., 1, :]

    def _link(self, q: torch.Tensor, tau_s: Optional[torch.Tensor]) -> torch.Tensor:
        if tau_s is None:
            return q
        if self._on["backlash"]:
            half = self._half_backlash.expand_as(q)
            self._b = torch.where(tau_s > 0, -half, torch.where(tau_s < 0, half, self._b))
            q = q + self._b
        if self._on["joint_stiffness"]:
            q = q - tau_s * self._compliance
        return q

    @staticmethod
    def _by_row(ages: list, pick):
        """``pick(age)`` for every row, each row at its own age (one call per distinct age)."""
        if len(set(ages)) == 1:
            return pick(ages[0])
        parts = {a: pick(a) for a in set(ages)}
        first = parts[ages[0]]
        rows = torch.tensor(ages, device=first[0].device if isinstance(first, tuple) else first.device).unsqueeze(-1)
        out = first
        for a, val in parts.items():
            if isinstance(out, tuple):
                out = tuple(torch.where(rows == a, v, o) for v, o in zip(val, out))
            else:
                out = torch.where(rows == a, val, out)
        return out

    def _state(self, age: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(reading, velocity) ``age`` control periods old (the start reading before that)."""
        i = max(0, len(self._hist) - 1 - age)
        read, qd_true = self._hist[i]
        if not self._on["fd_velocity"]:
            return read, qd_true
        # i == 0 is the start reading (at rest) while the history fills; once full, age <= max delay gives i >= 1
        fd = torch.zeros_like(read) if i == 0 else (read - self._hist[i - 1][0]) / self._dt
        return read, torch.where(self._true_velocity, qd_true, fd)

    def controller_state(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(q, qd) the controller gets now: the reading and its velocity, ``control_delay`` periods old."""
        return self._by_row(self._delay, self._state)

    def reading(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The newest joint reading and velocity (what a database records as ``q``, ``qd``)."""
        return self._state(0)

    def tip_position(self) -> torch.Tensor:
        """The true tip now (B, 3): true kinematics at the link angles (computed once per state)."""
        if self._tip is None:
            self._tip = self.dyn.tip_position(self.q_link)
        return self._tip

    def measure_tip(self, generator: Optional[torch.Generator] = None) -> torch.Tensor:
        """The tracker's tip: ``tracker_latency`` periods old, plus Gaussian noise of std ``tracker_noise``."""
        if self._tips is None:
            x = self.tip_position()
        else:
            x = self._by_row(self._latency, lambda a: self._tips[max(0, len(self._tips) - 1 - a)])
        if self._on["tracker_noise"]:
            x = x + self._noise * torch.randn(x.shape, generator=generator, dtype=x.dtype, device=x.device)
        return x

    # ------------------------------------------------------------------ dynamics
    def step(self, tau: torch.Tensor, tau_dist: torch.Tensor) -> None:
        """Advance one control period under the commanded torque ``tau`` (held) plus the disturbance ``tau_dist``."""
        on, q, qd, dt = self._on, self.q, self.qd, self._dt
        tau_m = torch.maximum(torch.minimum(tau, self._tau_max), -self._tau_max) if on["tau_max"] else tau
        H = jac = None
        if on["dry"] or on["payload_mass"]:
            H, jac = mass_matrix_and_tip_jacobian(self.dyn, q)
        total = tau_m + tau_dist
        if on["payload_mass"]:
            total = total + self._payload_torque(q, jac)
        q_new, qd_new = self.dyn.step(q, qd, total, dt)
        tau_f = 0.0
        if on["dry"]:
            m_inv = torch.cholesky_inverse(torch.linalg.cholesky(H))
            bound = dt * (self._coulomb + self._load * tau_m.abs())
            p = friction_impulse(qd_new, m_inv, bound, self._p, self._sweeps)
            dv = (m_inv @ p.unsqueeze(-1)).squeeze(-1)
            qd_new = qd_new + dv
            q_new = q_new + 0.5 * dt * dv  # a constant friction torque f over the step moves q by h^2/2 M^-1 f
            self._p, tau_f = p, p / dt
        if on["transmission"]:  # torque through the gear: motor + friction - rotor inertia x acceleration
            self.tau_s = tau_m + tau_f - self._viscous * 0.5 * (qd + qd_new) - self.dyn.armature * (qd_new - qd) / dt
        self.q, self.qd = q_new, qd_new
        self.q_link = self._link(q_new, self.tau_s)
        self._tip = None
        self._hist.append((self._read(q_new), qd_new))
        if self._tips is not None:
            self._tips.append(self.tip_position())


class GuardedDynamics:
    """The plant, seen by :func:`~snake_rl.controllers.simulate.closed_loop` through this wrapper: rows whose state stops being finite are frozen.

    :meth:`step` advances every row with the real dynamics. A row whose new ``q`` or ``qd`` is not
    finite (or, when the batched step raises a ``RuntimeError``, whose own one-row step raises) is
    flagged in :attr:`failed` (with the time in :attr:`failed_at`), kept at its last finite posture
    with zero velocity and not stepped again, so the other rows run on (closed_loop would otherwise
    abort the whole batch). Every other attribute is the wrapped plant's. The plant must not be
    ``scaled`` per row (rows are sliced when some have failed).
    """

    def __init__(self, dyn, batch_size: int) -> None:
        self._dyn = dyn
        self.failed = torch.zeros(batch_size, dtype=torch.bool)
        self.failed_at = torch.full((batch_size,), math.nan, dtype=torch.float64)
        self._t = 0.0

    def __getattr__(self, name):
        return getattr(self._dyn, name)

    def _step_rows(self, q, qd, tau, dt):
        return step_isolating_failures(lambda a, b, c: self._dyn.step(a, b, c, dt), q, qd, tau, errors=(RuntimeError,))

    def step(self, q, qd, tau, dt):
        tau = torch.nan_to_num(tau, nan=0.0, posinf=0.0, neginf=0.0)
        self._t += float(dt)
        if not bool(self.failed.any()):
            q_new, qd_new = self._step_rows(q, qd, tau, dt)
        else:  # failed rows stay frozen and are not stepped again
            alive = (~self.failed).nonzero().flatten()
            q_new, qd_new = q.clone(), torch.zeros_like(qd)
            if alive.numel():
                q_new[alive], qd_new[alive] = self._step_rows(q[alive], qd[alive], tau[alive], dt)
        bad = ~(torch.isfinite(q_new).all(-1) & torch.isfinite(qd_new).all(-1))
        if bool(bad.any()):
            new = bad & ~self.failed
            self.failed_at[new] = self._t
            self.failed |= bad
            keep = bad.unsqueeze(-1)
            q_new = torch.where(keep, q, q_new)
            qd_new = torch.where(keep, torch.zeros_like(qd), qd_new)
        return q_new, qd_new


__all__ = [
    "PlantConfig",
    "Plant",
    "GuardedDynamics",
    "EFFECTS",
    "IDEAL_VALUES",
    "without",
    "only",
    "ARCMIN",
    "DEGREE",
    "VELOCITY_SOURCES",
]
