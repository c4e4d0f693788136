"""Gymnasium env ``snake_rl/SnakeArm-v0``: one snake arm, the same task as :class:`~snake_rl.envs.SnakeEnv`.

Registered when ``snake_rl`` is imported (the entry point, and with it torch / TorchRL, is only
loaded by ``gym.make``)::

    import gymnasium as gym, snake_rl
    env = gym.make("snake_rl/SnakeArm-v0")                      # the paper's 2-link task
    env = gym.make("snake_rl/SnakeArm-v0", n_links=10, tau_max=100.0, disturbance="constant")
    env = gym.make("snake_rl/SnakeArm-v0", max_episode_steps=400)   # episode length

Keyword arguments are the options of :class:`~snake_rl.envs.config.SnakeArmConfig` except
``max_steps``: the episode length is the registration's ``max_episode_steps`` (200 = 10 s at
dt = 0.05 s, Gymnasium's ``TimeLimit`` sets ``truncated``); the env itself never truncates.
``terminated`` is set on divergence (non-finite state or |qd| > qd_max).

Spaces (float32 ``Box``): observation = concat(q, qd, extras) (8 values for 2 links), action =
joint torques in [-tau_max, tau_max] (clipped again inside). ``info`` holds ``reward_q``,
``reward_qd``, ``reward_tau``, ``disturbance`` and ``diverged``. ``reset(options={"q": ...,
"qd": ..., "q_target": ...})`` starts from a given state. The transition, reward and
disturbance are those of :class:`~snake_rl.envs.core.SnakeArmCore` (batch 1), as in ``SnakeEnv``.
"""

from __future__ import annotations

from typing import Any, Optional

import gymnasium as gym
import numpy as np
import torch

from snake_rl.envs.config import SnakeArmConfig
from snake_rl.envs.core import SnakeArmCore

ENV_ID = "snake_rl/SnakeArm-v0"  # registered in snake_rl/__init__.py with max_episode_steps=200


class SnakeArmEnv(gym.Env):
    """A single snake arm under torque control (see the module docstring).

    Args:
        render_mode: only ``None`` (no rendering).
        dtype: ``"float32"`` (default) or ``"float64"``: the precision of the simulation;
            observations are float32 either way.
        **options: :class:`SnakeArmConfig` options (``max_steps`` excluded).
    """

    metadata = {"render_modes": []}

    def __init__(self, render_mode: Optional[str] = None, dtype: str = "float32", **options: Any) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (SnakeArm-v0 does not render), got {render_mode!r}")
        if "max_steps" in options:
            raise ValueError(
                "max_steps is not an option of SnakeArm-v0: use gym.make(..., max_episode_steps=N)"
            )
        dtypes = {"float32": torch.float32, "float64": torch.float64}
        if dtype not in dtypes:
            raise ValueError(f"dtype must be one of {tuple(dtypes)}, got {dtype!r}")
        self.config = SnakeArmConfig(max_steps=None, **options)
        self.render_mode = None
        self.core = SnakeArmCore(self.config, 1, device="cpu", dtype=dtypes[dtype], seed=0)
        self._core_seeded = False
        obs_dim = sum(self.config.obs_sizes().values())
        tau = np.asarray(self.config.tau_max, dtype=np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-tau, tau, dtype=np.float32)

    def _obs(self) -> np.ndarray:
        return self.core.observation()["observation"][0].to(torch.float32).numpy().copy()

    def _info(self) -> dict[str, Any]:
        info = {k: float(self.core.info[k][0]) for k in ("reward_q", "reward_qd", "reward_tau")}
        info["disturbance"] = self.core.disturbance[0].to(torch.float32).numpy().copy()
        info["diverged"] = bool(self.core.info["diverged"][0])
        return info

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        if seed is not None or not self._core_seeded:
            # the torch generator of the core follows Gymnasium's np_random
            self.core.seed(int(self.np_random.integers(0, 2**62)))
            self._core_seeded = True
        state = {}
        for key, value in (options or {}).items():
            if key not in ("q", "qd", "q_target"):
                raise ValueError(f"reset options must be among ('q', 'qd', 'q_target'), got {key!r}")
            state[key] = torch.as_tensor(np.asarray(value, dtype=np.float64))
        self.core.reset(None, **state)
        return self._obs(), self._info()

    def step(self, action):
        a = torch.as_tensor(np.asarray(action, dtype=np.float64)).reshape(1, -1)
        res = self.core.step(a)
        return self._obs(), float(res["reward"][0]), bool(res["terminated"][0]), False, self._info()
