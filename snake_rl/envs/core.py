"""The batched snake-arm task in plain torch: state, resets, disturbances, reward, divergence.

:class:`SnakeArmCore` holds the state of ``B`` arms and is the single implementation behind the
TorchRL env :class:`~snake_rl.envs.SnakeEnv` (``B`` = its batch size) and the Gymnasium env
``snake_rl/SnakeArm-v0`` (``B = 1``). It never mutates a tensor it has handed out: every step
and reset builds new tensors, so rollouts that keep references stay valid.
"""

from __future__ import annotations

from typing import Optional

import torch

from snake_rl.dynamics import SnakeDynamics, wrap_angle
from snake_rl.dynamics.model import step_isolating_failures
from snake_rl.envs.config import SnakeArmConfig


def snake_reward(
    q: torch.Tensor,
    qd: torch.Tensor,
    tau: torch.Tensor,
    q_target: torch.Tensor,
    w_q: float,
    w_qd: float,
    w_tau: float,
) -> dict[str, torch.Tensor]:
    """Per-step reward ``-(w_q |q - q_target|^2 + w_qd |qd|^2 + w_tau |tau|^2)`` and its parts.

    All inputs ``(..., 2n)``; returns ``(...,)`` tensors ``reward``, ``reward_q``, ``reward_qd``,
    ``reward_tau`` (signed, so that the parts sum to ``reward``). Angles are not wrapped here
    (``SnakeArmConfig.wrap_angles`` wraps them before the call).
    """
    r_q = -w_q * (q - q_target).square().sum(-1)
    r_qd = -w_qd * qd.square().sum(-1)
    r_tau = -w_tau * tau.square().sum(-1)
    return {"reward": r_q + r_qd + r_tau, "reward_q": r_q, "reward_qd": r_qd, "reward_tau": r_tau}


def _uniform(lo: torch.Tensor, hi: torch.Tensor, batch: int, gen: torch.Generator) -> torch.Tensor:
    u = torch.rand(batch, lo.shape[-1], generator=gen, dtype=lo.dtype, device=lo.device)
    return lo + (hi - lo) * u


class SnakeArmCore:
    """State and transition of ``batch`` snake arms (see :class:`SnakeArmConfig` for the options).

    Args:
        config: the task options.
        batch: number of arms B (>= 1).
        device, dtype: of the state and of every output.
        seed: seed of the ``torch.Generator`` drawing initial states, targets, model scales and
            disturbances (``None``: seeded from torch's global generator).
    """

    def __init__(
        self,
        config: SnakeArmConfig,
        batch: int,
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float32,
        seed: Optional[int] = None,
    ) -> None:
        if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
            raise ValueError(f"batch_size must be a positive integer, got {batch!r}")
        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"dtype must be torch.float32 or torch.float64, got {dtype!r}")
        self.config = cfg = config
        self.batch = batch
        self.device = torch.device(device)
        self.dtype = dtype
        self.n_links, self.n_dof = cfg.n_links, cfg.n_dof
        kw = dict(dtype=dtype, device=self.device)
        self.base_dynamics = SnakeDynamics(
            cfg.params(),
            dtype=dtype,
            device=self.device,
            integrator=cfg.integrator,
            substeps=cfg.substeps,
            compile=cfg.compile_dynamics,
            algorithm=cfg.dynamics_algorithm,
        )
        t = lambda v: torch.tensor(v, **kw)  # noqa: E731
        self.tau_max = t(cfg.tau_max)
        self._q_target_fixed = t(cfg.q_target)
        self._q_target_range = None if cfg.q_target_range is None else tuple(map(t, cfg.q_target_range))
        self._init_q = tuple(map(t, cfg.init_q_range))
        self._init_qd = tuple(map(t, cfg.init_qd_range))
        self._mass_range = tuple(map(t, cfg.mass_scale_range))
        self._length_range = tuple(map(t, cfg.length_scale_range))
        self._dist_scale = t(cfg.disturbance_scale)
        self.rng = torch.Generator(device=self.device)
        self.seed(seed if seed is not None else int(torch.randint(0, 2**62, ()).item()))
        B, nd, n = batch, self.n_dof, self.n_links
        zeros = lambda *s: torch.zeros(*s, **kw)  # noqa: E731
        self.q, self.qd = zeros(B, nd), zeros(B, nd)
        self.q_target = self._q_target_fixed.expand(B, nd).clone()
        self.mass_scale, self.length_scale = torch.ones(B, n, **kw), torch.ones(B, n, **kw)
        self.disturbance = zeros(B, nd)  # applied during the last step
        self._held = zeros(B, nd)  # the current value of a "steps" disturbance
        self.step_count = torch.zeros(B, dtype=torch.long, device=self.device)
        self.info = self._zero_info()
        self.dynamics = self.base_dynamics
        self.reset()

    # ------------------------------------------------------------------ helpers
    def seed(self, seed: int) -> None:
        self.rng.manual_seed(int(seed))

    def _zero_info(self) -> dict[str, torch.Tensor]:
        kw = dict(dtype=self.dtype, device=self.device)
        z = torch.zeros(self.batch, **kw)
        return {
            "reward_q": z,
            "reward_qd": z,
            "reward_tau": z,
            "diverged": torch.zeros(self.batch, dtype=torch.bool, device=self.device),
        }

    def _rows(self, mask: Optional[torch.Tensor], new: torch.Tensor, old: torch.Tensor) -> torch.Tensor:
        if mask is None:
            return new
        return torch.where(mask.reshape(-1, *([1] * (new.dim() - 1))), new, old)

    def _state_arg(self, name: str, value, size: int) -> torch.Tensor:
        v = torch.as_tensor(value, dtype=self.dtype, device=self.device)
        if v.shape[-1:] != (size,) or v.dim() > 2 or (v.dim() == 2 and v.shape[0] != self.batch):
            raise ValueError(f"{name} must have shape ({self.batch}, {size}) or ({size},), got {tuple(v.shape)}")
        if not torch.isfinite(v).all():
            raise ValueError(f"{name} must be finite")
        return v.expand(self.batch, size).clone()

    # ------------------------------------------------------------------ reset
    def reset(
        self,
        mask: Optional[torch.Tensor] = None,
        q: Optional[torch.Tensor] = None,
        qd: Optional[torch.Tensor] = None,
        q_target: Optional[torch.Tensor] = None,
    ) -> None:
        """Start new episodes in the rows where ``mask`` (``(B,)`` bool; ``None``: all) is set.

        Full-batch draws are merged into the reset rows with ``torch.where`` (no data-dependent
        shapes). ``q``, ``qd``, ``q_target`` (``(B, 2n)`` or ``(2n,)``) replace the random draws.
        """
        B, nd = self.batch, self.n_dof
        if mask is not None:
            mask = torch.as_tensor(mask, device=self.device).reshape(-1).to(torch.bool)
            if mask.shape != (B,):
                raise ValueError(f"reset mask must have {B} entries, got {tuple(mask.shape)}")
        g = self.rng
        q_new = _uniform(*self._init_q, B, g) if q is None else self._state_arg("q", q, nd)
        qd_new = _uniform(*self._init_qd, B, g) if qd is None else self._state_arg("qd", qd, nd)
        if q_target is not None:
            target = self._state_arg("q_target", q_target, nd)
        elif self._q_target_range is not None:
            target = _uniform(*self._q_target_range, B, g)
        else:
            target = self._q_target_fixed.expand(B, nd)
        ms, ls = _uniform(*self._mass_range, B, g), _uniform(*self._length_range, B, g)
        if self.config.wrap_angles:
            q_new = wrap_angle(q_new)
        self.q, self.qd = self._rows(mask, q_new, self.q), self._rows(mask, qd_new, self.qd)
        self.q_target = self._rows(mask, target, self.q_target)
        self.mass_scale = self._rows(mask, ms, self.mass_scale)
        self.length_scale = self._rows(mask, ls, self.length_scale)
        zeros = torch.zeros_like(self.disturbance)
        self.disturbance = self._rows(mask, zeros, self.disturbance)
        self._held = self._rows(mask, zeros, self._held)
        self.step_count = self._rows(mask, torch.zeros_like(self.step_count), self.step_count)
        zero = self._zero_info()
        self.info = {k: self._rows(mask, zero[k], v) for k, v in self.info.items()}
        if self.config.randomizes_model:
            self.dynamics = self.base_dynamics.scaled(self.length_scale, self.mass_scale)

    # ------------------------------------------------------------------ step
    def _next_disturbance(self) -> torch.Tensor:
        mode, scale = self.config.disturbance, self._dist_scale
        B, nd = self.batch, self.n_dof
        if mode == "none":
            return torch.zeros(B, nd, dtype=self.dtype, device=self.device)
        if mode == "constant":
            return scale.expand(B, nd).clone()
        if mode == "gaussian":
            return scale * torch.randn(B, nd, generator=self.rng, dtype=self.dtype, device=self.device)
        # "steps": a new uniform draw in [-scale, scale] every disturbance_hold steps
        draw = scale * (2 * torch.rand(B, nd, generator=self.rng, dtype=self.dtype, device=self.device) - 1)
        fresh = self.step_count % self.config.disturbance_hold == 0
        self._held = self._rows(fresh, draw, self._held)
        return self._held

    def _integrate(self, q, qd, tau):
        dt = self.config.dt

        def row_step(i, qi, qdi, ti):  # a row alone, with its own model when models are randomised
            dyn = self.dynamics
            if self.config.randomizes_model:
                dyn = self.base_dynamics.scaled(self.length_scale[i : i + 1], self.mass_scale[i : i + 1])
            return dyn.step(qi, qdi, ti, dt)

        return step_isolating_failures(lambda a, b, c: self.dynamics.step(a, b, c, dt), q, qd, tau, row_step)

    def clip_action(self, action: torch.Tensor) -> torch.Tensor:
        """The applied torque: NaN -> 0, then clipped to [-tau_max, tau_max]."""
        a = torch.as_tensor(action, device=self.device).to(self.dtype)
        if a.shape != (self.batch, self.n_dof):
            raise ValueError(f"action must have shape ({self.batch}, {self.n_dof}), got {tuple(a.shape)}")
        return torch.nan_to_num(a, nan=0.0).clamp(-self.tau_max, self.tau_max)

    def step(self, action: torch.Tensor) -> dict[str, torch.Tensor]:
        """Advance every arm by ``dt`` under ``action`` (``(B, 2n)`` torques, clipped).

        Returns ``reward`` ``(B,)``, ``terminated``/``truncated``/``done`` ``(B,)`` bool, and
        ``tau`` (the applied torque); the new state and :attr:`info` are on the object.
        """
        cfg = self.config
        tau = self.clip_action(action)
        dist = self._next_disturbance()
        # a row that diverged and was not reset stays frozen (integrated from a dummy rest state)
        frozen = self.info["diverged"][:, None]
        q0 = torch.where(frozen, torch.zeros_like(self.q), self.q)
        qd0 = torch.where(frozen, torch.zeros_like(self.qd), self.qd)
        q1, qd1 = self._integrate(q0, qd0, tau + dist)
        keep = frozen.squeeze(-1) | ~(torch.isfinite(q1).all(-1) & torch.isfinite(qd1).all(-1))
        # a non-finite state never leaves the core: keep the last (finite) state in that row
        q1 = torch.where(keep[:, None], self.q, q1)
        qd1 = torch.where(keep[:, None], self.qd, qd1)
        diverged = keep | (qd1.abs().amax(-1) > cfg.qd_max)
        if cfg.wrap_angles:  # exact: the dynamics see q only through sines and cosines
            q1 = wrap_angle(q1)
            # the angle error wrapped too: q_target + wrap(q1 - q_target) is q1's nearest copy
            r = snake_reward(
                self.q_target + wrap_angle(q1 - self.q_target), qd1, tau, self.q_target, cfg.w_q, cfg.w_qd, cfg.w_tau
            )
        else:
            r = snake_reward(q1, qd1, tau, self.q_target, cfg.w_q, cfg.w_qd, cfg.w_tau)
        # a finite but huge state can overflow a square: keep every part finite (and their sum)
        floor = torch.finfo(self.dtype).min / 8
        r = {k: torch.nan_to_num(v, nan=floor, neginf=floor).clamp_min(floor) for k, v in r.items()}
        r["reward"] = r["reward_q"] + r["reward_qd"] + r["reward_tau"]
        reward = r["reward"]
        if cfg.divergence_penalty:
            reward = reward - cfg.divergence_penalty * diverged.to(self.dtype)
        self.q, self.qd, self.disturbance = q1, qd1, dist
        self.step_count = self.step_count + 1
        if cfg.max_steps is None:
            truncated = torch.zeros_like(diverged)
        else:
            truncated = self.step_count >= cfg.max_steps
        self.info = {
            "reward_q": r["reward_q"],
            "reward_qd": r["reward_qd"],
            "reward_tau": r["reward_tau"],
            "diverged": diverged,
        }
        return {
            "reward": reward,
            "terminated": diverged,
            "truncated": truncated,
            "done": diverged | truncated,
            "tau": tau,
        }

    # ------------------------------------------------------------------ outputs
    def observation(self) -> dict[str, torch.Tensor]:
        """``q``, ``qd``, the configured extra keys and ``observation`` (their concatenation)."""
        out = {"q": self.q, "qd": self.qd}
        for name in self.config.extra_obs:
            if name == "q_target":
                out[name] = self.q_target
            elif name == "tip":
                out[name] = self.dynamics.tip_position(self.q)
            elif name == "tip_target":
                out[name] = self.dynamics.tip_position(self.q_target)
            elif name == "mass_scale":
                out[name] = self.mass_scale
            else:
                out[name] = self.length_scale
        parts = list(out.values())
        for i, scale in enumerate((self.config.obs_q_scale, self.config.obs_qd_scale)):
            if scale != 1.0:  # the fixed observation normalisation (SnakeArmConfig.obs_q_scale)
                parts[i] = parts[i] / scale
        out["observation"] = torch.cat(parts, -1)
        return out
