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

Defaults of :class:`PlantConfig` are the realistic robot (``../shared/design/realistic-plant-sources.md``,
``docs/plant.md``); :meth:`PlantConfig.ideal` switches every effect off, which reproduces the
closed loop on the nominal model bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass
from typing import Optional

import torch

from snake_rl.dynamics import SnakeDynamics, SnakeParams
from snake_rl.dynamics.friction import friction_impulse, mass_matrix_and_tip_jacobian

ARCMIN = math.pi / (180.0 * 60.0)
DEGREE = math.pi / 180.0
VELOCITY_SOURCES = ("true", "finite_difference")


@dataclass
class PlantConfig:
    """Every effect of the realistic plant; defaults are the sourced ones (``docs/plant.md``).

    Attributes (units; default and source, numbers as in ``shared/design/realistic-plant-sources.md``):
        name: a label stored with the database (``ideal``, ``realistic``, ...).
        encoder_offset: rad, half-width of the i.i.d. uniform zero offset of every axis' encoder;
            0.5 deg, a magnetic sensor's specified error after zeroing [1, 2].
        link_length_error: m, half-width of the uniform error of every link length; 0.3 mm, ISO 2768-1
            class m for 30-120 mm [3].
        link_mass_error: relative half-width of the uniform error of every link mass; 0.1 (+-10 %),
            engineering estimate: cables, connectors and fasteners a CAD mass leaves out.
        payload_mass: kg, an unknown point mass at the tip; 0.02, engineering estimate: a tracker
            marker cluster on its mount.
        joint_stiffness: N m/rad per axis (quasi-static series spring); 5e3 (harmonic drive size 11-14,
            K2 3.4-6.1e3) [4, 5]; null: rigid.
        backlash: rad, total dead band of every axis; 10 arcmin (servo / planetary gears 6-20) [6, 7, 8].
        coulomb_friction: N m per axis; 0.3 (3 % of the 10 N m actuator's peak torque) [10, 7, 5].
        viscous_friction: N m s/rad per axis; 0.05 [10].
        load_friction: Coulomb friction growing with |tau| (fraction, >= 0); 0 (the sources' optional 0.15) [10].
        tau_max: N m, the actuator's torque limit per axis; 10 (the 10 N m servo / size-14 class the
            4.9 N m gravity load needs); null: unlimited.
        control_delay: control periods between an encoder read and the torque it yields (>= 0); 1
            (10 ms; polled buses 6-50 ms) [11, 12, 13].
        encoder_resolution: rad per count of the joint reading; 2 pi / 409600 (4096 counts per
            motor turn x 100 gear ratio) [6, 7]; 0: exact.
        velocity: the controller's joint velocity: ``finite_difference`` of consecutive readings, as
            a drive computes it, or ``true`` (the ideal plant).
        tracker_noise: m, std per axis of the tip tracker's noise; 1e-4 (motion capture) [14, 15].
        tracker_latency: control periods of tracker latency (>= 0); 1 (motion capture 6-7 ms) [16].
        friction_sweeps: Gauss-Seidel sweeps of the dry-friction solve per step (numerical, >= 1).
    """

    name: str = "realistic"
    encoder_offset: float = 0.5 * DEGREE
    link_length_error: float = 0.3e-3
    link_mass_error: float = 0.1
    payload_mass: float = 0.02
    joint_stiffness: Optional[float] = 5.0e3
    backlash: float = 10.0 * ARCMIN
    coulomb_friction: float = 0.3
    viscous_friction: float = 0.05
    load_friction: float = 0.0
    tau_max: Optional[float] = 10.0
    control_delay: int = 1
    encoder_resolution: float = 2.0 * math.pi / 409600.0
    velocity: str = "finite_difference"
    tracker_noise: float = 1.0e-4
    tracker_latency: int = 1
    friction_sweeps: int = 4

    def __post_init__(self) -> None:
        self.validate()

    @classmethod
    def ideal(cls, name: str = "ideal") -> "PlantConfig":
        """Every effect off: the plant is the nominal model, read exactly and without delay."""
        return cls(name=name, **IDEAL_VALUES)

    def validate(self, prefix: str = "") -> "PlantConfig":
        """Check every range; a ``ValueError`` names the field (``prefix`` + name) and its allowed range."""

        def need(ok: bool, key: str, allowed: str) -> None:
            if not ok:
                raise ValueError(f"{prefix}{key} must be {allowed}, got {getattr(self, key)!r}")

        def real(key: str, optional: bool = False, positive: bool = False) -> None:
            v = getattr(self, key)
            if optional and v is None:
                return
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and (v > 0 if positive else v >= 0)
            need(ok, key, ("null or " if optional else "") + ("a finite number > 0" if positive else "a finite number >= 0"))

        need(isinstance(self.name, str) and bool(self.name), "name", "a non-empty string")
        for key in ("encoder_offset", "link_length_error", "payload_mass", "backlash", "coulomb_friction",
                    "viscous_friction", "load_friction", "encoder_resolution", "tracker_noise"):
            real(key)
        real("link_mass_error")
        need(self.link_mass_error < 1, "link_mass_error", "in [0, 1) (a relative error; masses stay > 0)")
        real("joint_stiffness", optional=True, positive=True)
        real("tau_max", optional=True, positive=True)
        for key, lo in (("control_delay", 0), ("tracker_latency", 0), ("friction_sweeps", 1)):
            v = getattr(self, key)
            need(isinstance(v, int) and not isinstance(v, bool) and v >= lo, key, f"an integer >= {lo}")
        need(self.velocity in VELOCITY_SOURCES, "velocity", f"one of {VELOCITY_SOURCES}")
        return self

    def replace(self, **changes) -> "PlantConfig":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


#: The values that switch each effect off (PlantConfig.ideal).
IDEAL_VALUES = dict(encoder_offset=0.0, link_length_error=0.0, link_mass_error=0.0, payload_mass=0.0,
                    joint_stiffness=None, backlash=0.0, coulomb_friction=0.0, viscous_friction=0.0, load_friction=0.0,
                    tau_max=None, control_delay=0, encoder_resolution=0.0, velocity="true", tracker_noise=0.0,
                    tracker_latency=0)

#: The plant's effects, each as the fields that carry it (switched off with IDEAL_VALUES); the error budget's rows.
EFFECTS = {
    "encoder offsets": ("encoder_offset",),
    "link lengths": ("link_length_error",),
    "link masses": ("link_mass_error",),
    "payload": ("payload_mass",),
    "compliance": ("joint_stiffness",),
    "backlash": ("backlash",),
    "friction": ("coulomb_friction", "viscous_friction", "load_friction"),
    "torque limit": ("tau_max",),
    "control delay": ("control_delay",),
    "quantisation": ("encoder_resolution",),
    "velocity estimate": ("velocity",),
    "tracker": ("tracker_noise", "tracker_latency"),
}


def without(config: PlantConfig, *effects: str) -> PlantConfig:
    """``config`` with the named :data:`EFFECTS` switched off."""
    bad = [e for e in effects if e not in EFFECTS]
    if bad:
        raise ValueError(f"unknown plant effects {bad}; allowed {list(EFFECTS)}")
    return config.replace(**{f: IDEAL_VALUES[f] for e in effects for f in EFFECTS[e]})


def only(config: PlantConfig, *effects: str) -> PlantConfig:
    """``config`` with every effect but the named ones switched off."""
    return without(config, *[e for e in EFFECTS if e not in effects])


class Plant:
    """One robot: true parameters drawn from ``seed``, the closed-loop state, what its sensors give.

    Args:
        config: :class:`PlantConfig`.
        nominal: the nominal :class:`~snake_rl.dynamics.SnakeParams` (what the controller knows).
        seed: draws the robot's errors (offsets, lengths, masses) from one ``torch.Generator``, in
            that order, always all of them: switching one effect off leaves the others' draws alone.
        dtype, device, integrator, substeps: of the true ``SnakeDynamics``.

    Attributes (the robot's truth: for tests and evaluation, never handed to a controller):
        dyn: the true ``SnakeDynamics`` (may be replaced by a wrapper with its interface, e.g. a guard).
        true_params: its ``SnakeParams``. encoder_offset: (2n,) rad. payload_mass: kg.
    """

    def __init__(self, config: PlantConfig, nominal: SnakeParams, seed: Optional[int] = 0,
                 dtype: torch.dtype = torch.float64, device="cpu", integrator: str = "rk4", substeps: int = 1,
                 _dyn: Optional[SnakeDynamics] = None) -> None:
        self.config = config.validate("plant.")
        self.nominal, self.seed = nominal, seed
        n, nd = nominal.n_links, nominal.n_dof
        kw = dict(dtype=dtype, device=device)
        c = config
        if _dyn is not None:  # the ideal plant around an existing model (closed_loop without a plant)
            self.dyn, self.true_params = _dyn, _dyn.params
            self.encoder_offset = torch.zeros(nd, **kw)
        else:
            if isinstance(seed, bool) or not isinstance(seed, int):
                raise ValueError(f"plant seed must be an integer, got {seed!r}")
            g = torch.Generator().manual_seed(int(seed))
            u_off, u_len, u_mass = (2 * torch.rand(m, generator=g, dtype=torch.float64) - 1 for m in (nd, n, n))
            lengths = [a + c.link_length_error * float(u) for a, u in zip(nominal.lengths, u_len)]
            masses = [m * (1 + c.link_mass_error * float(u)) for m, u in zip(nominal.masses, u_mass)]
            damping = [d + c.viscous_friction for d in nominal.dampings]
            self.true_params = dataclasses.replace(nominal, link_length=lengths, link_mass=masses, damping=damping)
            self.dyn = SnakeDynamics(self.true_params, integrator=integrator, substeps=substeps, **kw)
            self.encoder_offset = (c.encoder_offset * u_off).to(**kw)
        self.payload_mass = float(c.payload_mass)
        self.n_dof = nd
        self.q = self.qd = self.q_link = None

    @classmethod
    def around(cls, dyn: SnakeDynamics) -> "Plant":
        """The ideal plant whose truth is ``dyn`` itself (possibly ``scaled`` per row)."""
        return cls(PlantConfig.ideal(), dyn.params, None, dtype=dyn.dtype, device=dyn.device, _dyn=dyn)

    def true_parameters(self) -> dict:
        """The robot's truth as plain values (JSON-ready): lengths, masses, offsets, payload."""
        return {"link_length": list(self.true_params.lengths), "link_mass": list(self.true_params.masses),
                "encoder_offset": self.encoder_offset.tolist(), "payload_mass": self.payload_mass,
                "damping": list(self.true_params.dampings)}

    # ------------------------------------------------------------------ state
    def reset(self, q_read: torch.Tensor, dt: float) -> None:
        """Start at rest where the encoders read ``q_read`` (B, 2n), holding the posture (static load);
        ``dt`` is the control period (of the finite-difference velocity)."""
        c = self.config
        self._dt = float(dt)
        self.q = q_read - self.encoder_offset if c.encoder_offset else q_read
        self.qd = torch.zeros_like(self.q)
        self._p = None  # friction impulse (warm start)
        self._b = torch.zeros_like(self.q)
        self.tau_s = None
        if self._transmission:
            self.tau_s = self.dyn.gravity(self.q) + self._payload_torque(self.q)
        self.q_link = self._link(self.q, self.tau_s)
        self._tip = None
        self._hist = deque([(self._read(self.q), self.qd)], maxlen=c.control_delay + 2)  # (reading, true qd)
        self._tips = deque([self.tip_position()], maxlen=c.tracker_latency + 1) if c.tracker_latency else None

    @property
    def _transmission(self) -> bool:
        return self.config.joint_stiffness is not None or self.config.backlash > 0

    def _read(self, q: torch.Tensor) -> torch.Tensor:
        r = q + self.encoder_offset if self.config.encoder_offset else q
        res = self.config.encoder_resolution
        return torch.round(r / res) * res if res else r

    def _payload_torque(self, q: torch.Tensor, jac: Optional[torch.Tensor] = None) -> torch.Tensor:
        """J_tip^T (0, -m_p g, 0): the payload's weight as joint torques."""
        if not self.payload_mass:
            return torch.zeros_like(q)
        jac = self.dyn.tip_jacobian(q) if jac is None else jac
        return -self.payload_mass * self.true_params.gravity * jac[..., 1, :]

    def _link(self, q: torch.Tensor, tau_s: Optional[torch.Tensor]) -> torch.Tensor:
        c = self.config
        if tau_s is None:
            return q
        if c.backlash:
            half = 0.5 * c.backlash
            self._b = torch.where(tau_s > 0, -half, torch.where(tau_s < 0, half, self._b))
            q = q + self._b
        if c.joint_stiffness is not None:
            q = q - tau_s / c.joint_stiffness
        return q

    def _state(self, age: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(reading, velocity) ``age`` control periods old (the oldest kept before the start)."""
        i = max(0, len(self._hist) - 1 - age)
        read, qd_true = self._hist[i]
        if self.config.velocity == "true":
            return read, qd_true
        if i == 0:  # the start reading (at rest): age <= control_delay never reaches index 0 once the history is full
            return read, torch.zeros_like(read)
        return read, (read - self._hist[i - 1][0]) / self._dt

    def controller_state(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(q, qd) the controller gets now: the reading and its velocity, ``control_delay`` periods old."""
        return self._state(self.config.control_delay)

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
        x = self._tips[0] if self._tips is not None else self.tip_position()
        if self.config.tracker_noise:
            x = x + self.config.tracker_noise * torch.randn(x.shape, generator=generator, dtype=x.dtype, device=x.device)
        return x

    # ------------------------------------------------------------------ dynamics
    def step(self, tau: torch.Tensor, tau_dist: torch.Tensor) -> None:
        """Advance one control period under the commanded torque ``tau`` (held) plus the disturbance ``tau_dist``."""
        c, q, qd, dt = self.config, self.q, self.qd, self._dt
        tau_m = tau if c.tau_max is None else torch.clamp(tau, -c.tau_max, c.tau_max)
        dry = c.coulomb_friction > 0 or c.load_friction > 0
        H = jac = None
        if dry or self.payload_mass:
            H, jac = mass_matrix_and_tip_jacobian(self.dyn, q)
        total = tau_m + tau_dist
        if self.payload_mass:
            total = total + self._payload_torque(q, jac)
        q_new, qd_new = self.dyn.step(q, qd, total, dt)
        tau_f = 0.0
        if dry:
            m_inv = torch.cholesky_inverse(torch.linalg.cholesky(H))
            bound = dt * (c.coulomb_friction + c.load_friction * tau_m.abs())
            p = friction_impulse(qd_new, m_inv, bound, self._p, c.friction_sweeps)
            dv = (m_inv @ p.unsqueeze(-1)).squeeze(-1)
            qd_new = qd_new + dv
            q_new = q_new + 0.5 * dt * dv  # a constant friction torque f over the step moves q by h^2/2 M^-1 f
            self._p, tau_f = p, p / dt
        if self._transmission:  # torque through the gear: motor + friction - rotor inertia x acceleration
            self.tau_s = (tau_m + tau_f - c.viscous_friction * 0.5 * (qd + qd_new)
                          - self.dyn.armature * (qd_new - qd) / dt)
        self.q, self.qd = q_new, qd_new
        self.q_link = self._link(q_new, self.tau_s)
        self._tip = None
        self._hist.append((self._read(q_new), qd_new))
        if self._tips is not None:
            self._tips.append(self.tip_position())


__all__ = ["PlantConfig", "Plant", "EFFECTS", "IDEAL_VALUES", "without", "only", "ARCMIN", "DEGREE", "VELOCITY_SOURCES"]
