"""One 2-link snake arm in Python floats: the NumPy backend of ``snake_rl/SnakeArm-v0``.

:class:`NumpyArmTask` is :class:`~snake_rl.envs.core.SnakeArmCore` for a single arm, step for
step (clipping, disturbances, frozen divergence, wrapped angles, reward floors and penalty, extra
observations), with the closed-form float64 dynamics of :mod:`snake_rl.dynamics.numpy_arm`
instead of batched torch: a step costs tens of microseconds instead of milliseconds. Random
draws come from the ``numpy.random.Generator`` passed in (the Gymnasium env's ``np_random``), so
a seed gives other draws than the torch backend; with the same start state and actions the
trajectories agree (``tests/test_gym_fast.py``).
"""

from __future__ import annotations

import math
from typing import Any, Optional

import numpy as np

from snake_rl.dynamics import numba_arm, numpy_arm
from snake_rl.envs.config import SnakeArmConfig

_TWO_PI = 2.0 * math.pi
#: reward parts are floored here, as SnakeArmCore floors them at finfo(float64).min / 8
_REWARD_FLOOR = float(np.finfo(np.float64).min) / 8


def _wrap(x: float) -> float:
    """``x`` wrapped to (-pi, pi], as :func:`snake_rl.envs.core.wrap_angle`."""
    return math.pi - (math.pi - x) % _TWO_PI


def _clip(a: float, m: float) -> float:
    """The applied torque of action ``a``: NaN -> 0, then clipped to [-m, m]."""
    if a != a:
        return 0.0
    return min(max(a, -m), m)


def _floor(r: float) -> float:
    """A reward part kept finite (NaN and -inf -> the floor)."""
    if r != r:
        return _REWARD_FLOOR
    return max(r, _REWARD_FLOOR)


def _finite(q, qd) -> bool:
    """Whether all 8 values are finite (the sum first: one test in the common case)."""
    if math.isfinite(q[0] + q[1] + q[2] + q[3] + qd[0] + qd[1] + qd[2] + qd[3]):
        return True
    ok = True
    for x in (q[0], q[1], q[2], q[3], qd[0], qd[1], qd[2], qd[3]):
        ok = ok and math.isfinite(x)
    return ok


def step(q, qd, tau, P, h, substeps, rk4):
    """The global that :func:`_transition` calls; :func:`transition` binds it (this one refuses)."""
    raise TypeError("gym_numpy._transition is a template: use transition(step, jit)")


def _transition(q, qd, action, tau_max, dist, q_target, P, h, substeps, rk4, frozen, wrap, w, qd_max):
    """One env step of the 2-link arm, written out for 4 coordinates (tuples of floats).

    Returns ``(q, qd, tau, r_q, r_qd, r_tau, diverged)``: the next state (the old one when the
    step is ``frozen`` or blows up), the applied torque, the floored reward parts (weights ``w``)
    and the divergence flag. ``step`` (the 2-link integrator), ``_clip``, ``_wrap``,
    ``_floor`` and ``_finite`` are globals: :mod:`snake_rl.dynamics.numba_arm` compiles this same function with
    compiled ones.
    """
    tau = (
        _clip(action[0], tau_max[0]),
        _clip(action[1], tau_max[1]),
        _clip(action[2], tau_max[2]),
        _clip(action[3], tau_max[3]),
    )
    nq, nqd, diverged = q, qd, True
    if not frozen:
        total = (tau[0] + dist[0], tau[1] + dist[1], tau[2] + dist[2], tau[3] + dist[3])
        q1, qd1 = step(q, qd, total, P, h, substeps, rk4)
        if _finite(q1, qd1):
            nq, nqd = q1, qd1
            diverged = max(max(abs(qd1[0]), abs(qd1[1])), max(abs(qd1[2]), abs(qd1[3]))) > qd_max
    if wrap:
        nq = (_wrap(nq[0]), _wrap(nq[1]), _wrap(nq[2]), _wrap(nq[3]))
        e = (
            _wrap(nq[0] - q_target[0]),
            _wrap(nq[1] - q_target[1]),
            _wrap(nq[2] - q_target[2]),
            _wrap(nq[3] - q_target[3]),
        )
    else:
        e = (nq[0] - q_target[0], nq[1] - q_target[1], nq[2] - q_target[2], nq[3] - q_target[3])
    r_q = _floor(-w[0] * (e[0] * e[0] + e[1] * e[1] + e[2] * e[2] + e[3] * e[3]))
    r_qd = _floor(-w[1] * (nqd[0] * nqd[0] + nqd[1] * nqd[1] + nqd[2] * nqd[2] + nqd[3] * nqd[3]))
    r_tau = _floor(-w[2] * (tau[0] * tau[0] + tau[1] * tau[1] + tau[2] * tau[2] + tau[3] * tau[3]))
    return nq, nqd, tau, r_q, r_qd, r_tau, diverged


def transition(step, jit: bool):
    """:func:`_transition` with ``step`` as its integrator; compiled by Numba when ``jit``."""
    name = f"transition_{step.__name__}"
    if jit:
        return numba_arm.compile_with(
            _transition, name, step=step, _clip=_clip, _wrap=_wrap, _floor=_floor, _finite=_finite
        )
    return numpy_arm.rebind(_transition, name, step=step)


class NumpyArmTask:
    """State and transition of one 2-link snake arm (options: :class:`SnakeArmConfig`)."""

    def __init__(self, config: SnakeArmConfig, jit: Optional[bool] = None) -> None:
        if config.n_links != numpy_arm.N_LINKS:
            raise ValueError(
                f"backend='numpy' needs n_links = {numpy_arm.N_LINKS}, got {config.n_links} (use backend='torch')"
            )
        if config.compile_dynamics:
            raise ValueError("compile_dynamics=True is an option of backend='torch'")
        self.config = cfg = config
        self.params = cfg.params()
        if jit not in (None, True, False):
            raise ValueError(f"jit must be None (Numba when installed), True or False, got {jit!r}")
        if jit and not numba_arm.AVAILABLE:
            raise ValueError("jit=True needs numba: pip install 'snake_rl[fast]' (or jit=None / False)")
        #: whether the step runs the Numba-compiled dynamics
        self.jit = numba_arm.AVAILABLE if jit is None else jit
        step = (numba_arm.stepper if self.jit else numpy_arm.stepper)(cfg.kinematics)
        self._transition = transition(step, self.jit)
        self._rk4 = cfg.integrator == "rk4"  # a bool: see numpy_arm._step
        self._consts = (cfg.wrap_angles, (cfg.w_q, cfg.w_qd, cfg.w_tau), cfg.qd_max)
        self._h = cfg.dt / cfg.substeps
        self._tau_max = tuple(float(t) for t in cfg.tau_max)
        nd = cfg.n_dof
        self.q, self.qd = [0.0] * nd, [0.0] * nd
        self.q_target = list(cfg.q_target)
        self.mass_scale, self.length_scale = [1.0] * cfg.n_links, [1.0] * cfg.n_links
        self.disturbance, self._held = [0.0] * nd, [0.0] * nd
        self.step_count = 0
        self.info: dict[str, Any] = {}
        self._set_model()

    def _set_model(self) -> None:
        self.model = numpy_arm.arm_model(self.params, self.length_scale, self.mass_scale)
        # what the transition gets: the kernels unpack P by position, and Numba's dispatcher unboxes a
        # plain tuple faster than the NamedTuple
        self._model_args = (tuple(self.model), self._h, self.config.substeps, self._rk4)

    def _zero_info(self) -> None:
        self.info = {"reward_q": 0.0, "reward_qd": 0.0, "reward_tau": 0.0, "diverged": False}

    @staticmethod
    def _uniform(rng: np.random.Generator, bounds) -> list[float]:
        lo, hi = (np.asarray(b, dtype=np.float64) for b in bounds)
        return (lo + (hi - lo) * rng.random(lo.shape[0])).tolist()

    def _state_arg(self, name: str, value, size: int) -> list[float]:
        v = np.asarray(value, dtype=np.float64).reshape(-1)
        if v.shape != (size,):
            raise ValueError(f"{name} must have shape ({size},), got {np.shape(value)}")
        if not np.isfinite(v).all():
            raise ValueError(f"{name} must be finite")
        return v.tolist()

    def reset(self, rng: np.random.Generator, q=None, qd=None, q_target=None) -> None:
        """A new episode: random start state (and target / model scales when ranges are set)."""
        cfg, nd = self.config, self.config.n_dof
        q = self._uniform(rng, cfg.init_q_range) if q is None else self._state_arg("q", q, nd)
        qd = self._uniform(rng, cfg.init_qd_range) if qd is None else self._state_arg("qd", qd, nd)
        if q_target is not None:
            self.q_target = self._state_arg("q_target", q_target, nd)
        elif cfg.q_target_range is not None:
            self.q_target = self._uniform(rng, cfg.q_target_range)
        else:
            self.q_target = list(cfg.q_target)
        self.mass_scale = self._uniform(rng, cfg.mass_scale_range)
        self.length_scale = self._uniform(rng, cfg.length_scale_range)
        self.q = [_wrap(x) for x in q] if cfg.wrap_angles else q
        self.qd = qd
        self.disturbance, self._held = [0.0] * nd, [0.0] * nd
        self.step_count = 0
        self._zero_info()
        if cfg.randomizes_model:
            self._set_model()

    def _next_disturbance(self, rng: np.random.Generator) -> list[float]:
        cfg = self.config
        mode = cfg.disturbance
        if mode == "none":
            return [0.0] * cfg.n_dof
        scale = cfg.disturbance_scale
        if mode == "constant":
            return list(scale)
        if mode == "gaussian":
            return (np.asarray(scale) * rng.standard_normal(cfg.n_dof)).tolist()
        if self.step_count % cfg.disturbance_hold == 0:  # "steps": a new draw every disturbance_hold steps
            self._held = (np.asarray(scale) * (2.0 * rng.random(cfg.n_dof) - 1.0)).tolist()
        return self._held

    def step(self, action, rng: np.random.Generator) -> tuple[float, bool]:
        """Advance by ``dt`` under ``action`` (4 torques, NaN -> 0, clipped); returns (reward, terminated)."""
        cfg = self.config
        dist = self._next_disturbance(rng)
        args = (
            tuple(self.q),
            tuple(self.qd),
            tuple([float(a) for a in action]),
            self._tau_max,
            tuple(dist),
            tuple(self.q_target),
        )
        # a diverged arm that was not reset stays where it was, as in SnakeArmCore
        frozen = self.info["diverged"]
        try:
            out = self._transition(*args, *self._model_args, frozen, *self._consts)
        except numpy_arm.FLOAT_ERRORS:  # blown up inside the integrator: as a non-finite state
            out = self._transition(*args, *self._model_args, True, *self._consts)
        q, qd, _, r_q, r_qd, r_tau, diverged = out
        reward = r_q + r_qd + r_tau
        if cfg.divergence_penalty and diverged:
            reward -= cfg.divergence_penalty
        self.q, self.qd, self.disturbance = list(q), list(qd), dist
        self.step_count += 1
        self.info = {"reward_q": r_q, "reward_qd": r_qd, "reward_tau": r_tau, "diverged": diverged}
        return reward, diverged

    def tip_position(self, q) -> list[float]:
        return list(numpy_arm.tip_position(q, self.model, self.config.kinematics))

    def observation(self, out: Optional[np.ndarray] = None) -> np.ndarray:
        """concat(q, qd, extras) as float32 (``SnakeArmCore.observation()["observation"]``)."""
        cfg = self.config
        values = list(self.q) if cfg.obs_q_scale == 1.0 else [x / cfg.obs_q_scale for x in self.q]
        values += self.qd if cfg.obs_qd_scale == 1.0 else [x / cfg.obs_qd_scale for x in self.qd]
        for name in self.config.extra_obs:
            if name == "q_target":
                values += self.q_target
            elif name == "tip":
                values += self.tip_position(self.q)
            elif name == "tip_target":
                values += self.tip_position(self.q_target)
            elif name == "mass_scale":
                values += self.mass_scale
            else:
                values += self.length_scale
        return np.array(values, dtype=np.float32)
