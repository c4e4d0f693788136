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

from snake_rl.dynamics import numpy_arm
from snake_rl.envs.config import SnakeArmConfig

_TWO_PI = 2.0 * math.pi
#: reward parts are floored here, as SnakeArmCore floors them at finfo(float64).min / 8
_REWARD_FLOOR = float(np.finfo(np.float64).min) / 8


def _wrap(x: float) -> float:
    """``x`` wrapped to (-pi, pi], as :func:`snake_rl.envs.core.wrap_angle`."""
    return math.pi - (math.pi - x) % _TWO_PI


class NumpyArmTask:
    """State and transition of one 2-link snake arm (options: :class:`SnakeArmConfig`)."""

    def __init__(self, config: SnakeArmConfig) -> None:
        if config.n_links != numpy_arm.N_LINKS:
            raise ValueError(
                f"backend='numpy' needs n_links = {numpy_arm.N_LINKS}, got {config.n_links} (use backend='torch')"
            )
        if config.compile_dynamics:
            raise ValueError("compile_dynamics=True is an option of backend='torch'")
        self.config = cfg = config
        self.params = cfg.params()
        self._kernel = numpy_arm.KERNELS[cfg.kinematics]
        self._h = cfg.dt / cfg.substeps
        self._tau_max = tuple(cfg.tau_max)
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
        self._qdd = self._kernel(self.model)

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

    def _integrate(self, tau: list[float]):
        try:
            q, qd = numpy_arm.step(
                self.q, self.qd, tau, self._qdd, self._h, self.config.substeps, self.config.integrator
            )
        except numpy_arm.FLOAT_ERRORS:
            return None
        if not math.isfinite(sum(q) + sum(qd)) and not all(map(math.isfinite, q + qd)):
            return None
        return list(q), list(qd)

    def step(self, action, rng: np.random.Generator) -> tuple[float, bool]:
        """Advance by ``dt`` under ``action`` (4 torques, NaN -> 0, clipped); returns (reward, terminated)."""
        cfg = self.config
        tau = [0.0 if a != a else min(max(a, -m), m) for a, m in zip(action, self._tau_max)]
        dist = self._next_disturbance(rng)
        # a diverged arm that was not reset stays where it was, as in SnakeArmCore
        new = None if self.info["diverged"] else self._integrate([t + d for t, d in zip(tau, dist)])
        if new is None:
            q, qd, diverged = self.q, self.qd, True
        else:
            (q, qd), m = new, cfg.qd_max
            diverged = max(map(abs, qd)) > m
        qt = self.q_target
        if cfg.wrap_angles:
            q = [_wrap(x) for x in q]
            err = [_wrap(x - t) for x, t in zip(q, qt)]
        else:
            err = [x - t for x, t in zip(q, qt)]
        parts = (
            -cfg.w_q * sum(e * e for e in err),
            -cfg.w_qd * sum(v * v for v in qd),
            -cfg.w_tau * sum(t * t for t in tau),
        )
        # a finite but huge state can overflow a square: keep every part finite (and their sum)
        r_q, r_qd, r_tau = (max(r, _REWARD_FLOOR) if r == r else _REWARD_FLOOR for r in parts)
        reward = r_q + r_qd + r_tau
        if cfg.divergence_penalty and diverged:
            reward -= cfg.divergence_penalty
        self.q, self.qd, self.disturbance = q, qd, dist
        self.step_count += 1
        self.info = {"reward_q": r_q, "reward_qd": r_qd, "reward_tau": r_tau, "diverged": diverged}
        return reward, diverged

    def tip_position(self, q) -> list[float]:
        return list(numpy_arm.tip_position(q, self.model, self.config.kinematics))

    def observation(self, out: Optional[np.ndarray] = None) -> np.ndarray:
        """concat(q, qd, extras) as float32 (``SnakeArmCore.observation()["observation"]``)."""
        values = self.q + self.qd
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
