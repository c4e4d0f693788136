"""``gym.make_vec("snake_rl/SnakeArm-v0", num_envs=N)``: N arms batched in one torch core.

:class:`SnakeArmVectorEnv` is a :class:`gymnasium.vector.VectorEnv` over
:class:`~snake_rl.envs.core.SnakeArmCore` (the transition of the TorchRL ``SnakeEnv``, without the
TensorDict layer): one batched step for all sub-envs instead of N Python envs. It is the
registered ``vector_entry_point``, so ``gym.make_vec(ENV_ID, num_envs=N)`` (or
``vectorization_mode="vector_entry_point"``) builds it; ``vectorization_mode="sync"`` / ``"async"``
still build Gymnasium's own vectors of single envs.

Autoreset (``autoreset_mode``, Gymnasium 1.x semantics): ``"NextStep"`` (default: the step after
an episode ended resets that sub-env, ignores its action and returns its first observation with
reward 0 and both flags False), ``"SameStep"`` (the ending step resets at once and puts the last
observation and info in ``info["final_obs"]`` / ``info["final_info"]``), ``"Disabled"`` (reset
sub-envs yourself with ``reset(options={"reset_mask": mask})``). Episodes truncate after
``max_episode_steps`` (the registration's 200; ``None``: never) and terminate on divergence.
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from snake_rl.dtypes import float_dtype
from snake_rl.envs.config import SnakeArmConfig
from snake_rl.envs.core import SnakeArmCore

INFO_KEYS = ("reward_q", "reward_qd", "reward_tau", "diverged")
STATE_OPTIONS = ("q", "qd", "q_target")


class SnakeArmVectorEnv(VectorEnv):
    """``num_envs`` snake arms stepped as one batch (module docstring).

    Args:
        num_envs: number of sub-envs (>= 1).
        max_episode_steps: steps before ``truncated`` (>= 1) or ``None``.
        autoreset_mode: an :class:`AutoresetMode` or its value (``"NextStep"``, ``"SameStep"``, ``"Disabled"``).
        dtype: ``"float32"`` (default) or ``"float64"``: the simulation's precision (observations float32).
        device: torch device of the core.
        render_mode: only ``None``.
        **options: :class:`SnakeArmConfig` options (``max_steps`` excluded).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int,
        max_episode_steps: Optional[int] = 200,
        autoreset_mode=AutoresetMode.NEXT_STEP,
        dtype: str = "float32",
        device: str = "cpu",
        render_mode: Optional[str] = None,
        **options: Any,
    ) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (SnakeArm-v0 does not render), got {render_mode!r}")
        if "max_steps" in options:
            raise ValueError("max_steps is not an option of SnakeArm-v0: use max_episode_steps=N")
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        try:
            self.autoreset_mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(
                f"autoreset_mode must be one of {[m.value for m in AutoresetMode]}, got {autoreset_mode!r}"
            ) from None
        torch_dtype = float_dtype(dtype)
        self.metadata = {**self.metadata, "autoreset_mode": self.autoreset_mode}
        self.config = SnakeArmConfig(max_steps=max_episode_steps, **options)
        self.num_envs = num_envs
        self.render_mode = None
        self.core = SnakeArmCore(self.config, num_envs, device=device, dtype=torch_dtype, seed=0)
        self._core_seeded = False
        obs_dim = sum(self.config.obs_sizes().values())
        tau = np.asarray(self.config.tau_max, dtype=np.float32)
        self.single_observation_space = spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float32)
        self.single_action_space = spaces.Box(-tau, tau, dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._autoreset = np.zeros(num_envs, dtype=bool)

    # ------------------------------------------------------------------ outputs
    def _obs(self) -> np.ndarray:
        return self.core.observation()["observation"].to(torch.float32).cpu().numpy()

    def _info(self) -> dict[str, Any]:
        core, n = self.core, self.num_envs
        info: dict[str, Any] = {k: core.info[k].cpu().numpy() for k in INFO_KEYS}
        info["disturbance"] = core.disturbance.to(torch.float32).cpu().numpy()
        for k in list(info):
            info[f"_{k}"] = np.ones(n, dtype=bool)
        return info

    def _mask(self, mask) -> torch.Tensor:
        m = np.asarray(mask)
        if m.shape != (self.num_envs,) or m.dtype != np.bool_:
            raise ValueError(f"reset_mask must be a bool array of shape ({self.num_envs},), got {m.dtype} {m.shape}")
        return torch.as_tensor(m, device=self.core.device)

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        """Reset all sub-envs, or those of ``options["reset_mask"]``; ``options`` may also set ``q``, ``qd``, ``q_target``."""
        super().reset(seed=seed)
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        for key in options:
            if key not in STATE_OPTIONS:
                raise ValueError(f"reset options must be among {('reset_mask',) + STATE_OPTIONS}, got {key!r}")
        if seed is not None or not self._core_seeded:
            # the torch generator of the core follows Gymnasium's np_random
            self.core.seed(int(self.np_random.integers(0, 2**62)))
            self._core_seeded = True
        state = {k: torch.as_tensor(np.asarray(v, dtype=np.float64)) for k, v in options.items()}
        mask_t = None if mask is None else self._mask(mask)
        self.core.reset(mask_t, **state)
        if mask is None:
            self._autoreset[:] = False
        else:
            self._autoreset[np.asarray(mask)] = False
        return self._obs(), self._info()

    def step(self, actions):
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != (self.num_envs, self.config.n_dof):
            raise ValueError(f"actions must have shape ({self.num_envs}, {self.config.n_dof}), got {a.shape}")
        res = self.core.step(torch.as_tensor(a, device=self.core.device))
        reward = res["reward"].cpu().numpy().astype(np.float64)
        terminated, truncated = res["terminated"].cpu().numpy(), res["truncated"].cpu().numpy()
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            ended = self._autoreset
            if ended.any():  # these sub-envs ended on the last step: this step only resets them
                self.core.reset(torch.as_tensor(ended, device=self.core.device))
                reward = np.where(ended, 0.0, reward)
                terminated, truncated = terminated & ~ended, truncated & ~ended
            self._autoreset = terminated | truncated
            return self._obs(), reward, terminated, truncated, self._info()
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            done = terminated | truncated
            obs, info = self._obs(), self._info()
            if done.any():
                final_obs = np.full(self.num_envs, None, dtype=object)
                for i in np.flatnonzero(done):
                    final_obs[i] = obs[i]
                final_info = dict(info)
                self.core.reset(torch.as_tensor(done, device=self.core.device))
                obs, info = self._obs(), self._info()
                info.update(final_obs=final_obs, _final_obs=done.copy(), final_info=final_info, _final_info=done.copy())
            return obs, reward, terminated, truncated, info
        return self._obs(), reward, terminated, truncated, self._info()
