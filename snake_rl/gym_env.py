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
disturbance are those of :class:`~snake_rl.envs.core.SnakeArmCore`, as in ``SnakeEnv``.

Backends (``backend=``): ``"numpy"``: the 2-link arm in Python floats with the closed-form float64
dynamics (:class:`~snake_rl.envs.gym_numpy.NumpyArmTask`, random draws from ``np_random``);
``"torch"``: ``SnakeArmCore`` with batch 1 (any ``n_links``, ``dtype`` float32 or float64, the
torch generator seeded from ``np_random``); ``"auto"`` (default): numpy for 2 links, else torch.
``gym.make_vec(ENV_ID, num_envs=N, vectorization_mode="vector_entry_point")`` gives the batched
torch env :class:`~snake_rl.envs.gym_vector.SnakeArmVectorEnv`.
"""

from __future__ import annotations

from typing import Any, Optional

import gymnasium as gym
import numpy as np
import torch

from snake_rl.dtypes import float_dtype
from snake_rl.dynamics import SnakeDynamics
from snake_rl.dynamics.numpy_arm import N_LINKS as NUMPY_N_LINKS
from snake_rl.envs.config import SnakeArmConfig
from snake_rl.envs.core import SnakeArmCore
from snake_rl.envs.gym_numpy import NumpyArmTask
from snake_rl.envs.render import ArmRenderer, HumanViewer, has_display

ENV_ID = "snake_rl/SnakeArm-v0"  # registered in snake_rl/__init__.py with max_episode_steps=200
BACKENDS = ("auto", "numpy", "torch")
RENDER_MODES = ("rgb_array", "human")


class SnakeArmEnv(gym.Env):
    """A single snake arm under torque control (see the module docstring).

    Args:
        render_mode: ``None``, ``"rgb_array"`` (:meth:`render` returns an HxWx3 uint8 frame of the
            arm in 3-D, drawn from the forward kinematics, with the target posture) or ``"human"``
            (the same frame in a window; needs a display).
        backend: ``"auto"`` (default: ``"numpy"`` for 2 links without ``compile_dynamics``, else
            ``"torch"``), ``"numpy"`` or ``"torch"`` (module docstring).
        dtype: precision of the simulation: ``"float64"`` only for numpy (the default there),
            ``"float32"`` (the default) or ``"float64"`` for torch; observations are float32 either way.
        jit: numpy backend only: ``None`` (default) runs the Numba-compiled dynamics
            (:mod:`snake_rl.dynamics.numba_arm`) when Numba is installed, the Python-float kernels
            otherwise; ``True`` requires Numba; ``False`` always runs the Python kernels. The same
            arithmetic either way (agreement to 1e-12 is tested).
        **options: :class:`SnakeArmConfig` options (``max_steps`` excluded).
    """

    # "human" only where a window can open (gymnasium's check_env makes an env of every listed mode)
    metadata = {"render_modes": [m for m in RENDER_MODES if m != "human" or has_display()], "render_fps": 20}

    def __init__(
        self,
        render_mode: Optional[str] = None,
        backend: str = "auto",
        dtype: Optional[str] = None,
        jit: Optional[bool] = None,
        **options: Any,
    ) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be None or one of {RENDER_MODES}, got {render_mode!r}")
        if "max_steps" in options:
            raise ValueError("max_steps is not an option of SnakeArm-v0: use gym.make(..., max_episode_steps=N)")
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        self.config = SnakeArmConfig(max_steps=None, **options)
        if backend == "auto":
            numpy_ok = self.config.n_links == NUMPY_N_LINKS and not self.config.compile_dynamics
            backend = "numpy" if numpy_ok else "torch"
        self.backend = backend
        self.render_mode = render_mode
        self._renderer: Optional[ArmRenderer] = None
        self._viewer: Optional[HumanViewer] = None
        if backend == "numpy":
            if dtype not in (None, "float64"):
                raise ValueError(f"dtype must be 'float64' (or None) with backend='numpy', got {dtype!r}")
            self.task = NumpyArmTask(self.config, jit=jit)
            self.core = None
        else:
            if jit is not None:
                raise ValueError(f"jit is an option of backend='numpy', got jit={jit!r} with backend='torch'")
            torch_dtype = float_dtype("float32" if dtype is None else dtype)
            self.core = SnakeArmCore(self.config, 1, device="cpu", dtype=torch_dtype, seed=0)
            self.task = None
        self._core_seeded = False
        obs_dim = sum(self.config.obs_sizes().values())
        tau = np.asarray(self.config.tau_max, dtype=np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-tau, tau, dtype=np.float32)

    def _obs(self) -> np.ndarray:
        if self.task is not None:
            return self.task.observation()
        return self.core.observation()["observation"][0].to(torch.float32).numpy().copy()

    def _info(self) -> dict[str, Any]:
        if self.task is not None:
            info = dict(self.task.info)
            info["disturbance"] = np.array(self.task.disturbance, dtype=np.float32)
            return info
        info = {k: float(self.core.info[k][0]) for k in ("reward_q", "reward_qd", "reward_tau")}
        info["disturbance"] = self.core.disturbance[0].to(torch.float32).numpy().copy()
        info["diverged"] = bool(self.core.info["diverged"][0])
        return info

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        for key in options or {}:
            if key not in ("q", "qd", "q_target"):
                raise ValueError(f"reset options must be among ('q', 'qd', 'q_target'), got {key!r}")
        if self.task is not None:
            self.task.reset(self.np_random, **(options or {}))
            return self._obs(), self._info()
        if seed is not None or not self._core_seeded:
            # the torch generator of the core follows Gymnasium's np_random
            self.core.seed(int(self.np_random.integers(0, 2**62)))
            self._core_seeded = True
        state = {k: torch.as_tensor(np.asarray(v, dtype=np.float64)) for k, v in (options or {}).items()}
        self.core.reset(None, **state)
        return self._obs(), self._info()

    def step(self, action):
        if self.task is not None:
            a = action.tolist() if isinstance(action, np.ndarray) else np.asarray(action, dtype=np.float64).tolist()
            if len(a) != self.config.n_dof or not isinstance(a[0], float):
                raise ValueError(f"action must have shape ({self.config.n_dof},), got {np.shape(action)}")
            reward, terminated = self.task.step(a, self.np_random)
            return self.task.observation(), reward, terminated, False, self._info()
        a = torch.as_tensor(np.asarray(action, dtype=np.float64)).reshape(1, -1)
        res = self.core.step(a)
        return self._obs(), float(res["reward"][0]), bool(res["terminated"][0]), False, self._info()

    # ------------------------------------------------------------------ rendering
    def _state(self) -> tuple[torch.Tensor, torch.Tensor, list, int]:
        """``(q, q_target, length_scale, step_count)`` of the arm, whichever backend runs it."""
        if self.task is not None:
            t = self.task
            return (
                torch.tensor([t.q], dtype=torch.float64),
                torch.tensor([t.q_target], dtype=torch.float64),
                list(t.length_scale),
                int(t.step_count),
            )
        c = self.core
        return c.q[:1].double(), c.q_target[:1].double(), c.length_scale[0].tolist(), int(c.step_count[0])

    def render(self) -> Optional[np.ndarray]:
        """The arm at its current pose (``render_mode="rgb_array"``: returned; ``"human"``: shown)."""
        if self.render_mode is None:
            gym.logger.warn(
                "SnakeArm-v0.render() called without a render_mode (gym.make(..., render_mode='rgb_array'))"
            )
            return None
        q, q_target, length_scale, steps = self._state()
        dyn = SnakeDynamics(self.config.params(), dtype=torch.float64).scaled(
            length_scale=torch.tensor(length_scale, dtype=torch.float64)
        )
        if self._renderer is None:
            self._renderer = ArmRenderer.for_dynamics(dyn)
        with torch.no_grad():
            joints, target = dyn.forward_kinematics(q)[0], dyn.forward_kinematics(q_target)[0]
        frame = self._renderer.frame(joints, target_joints=target, target_tip=target[-1], t=steps * self.config.dt)
        if self.render_mode == "human":
            self._viewer = self._viewer or HumanViewer()
            self._viewer.show(frame)
            return None
        return frame

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()
