"""TorchRL environment of the snake manipulator: batched, batch-locked, TensorDict-native.

Modelled on TorchRL's batched custom envs (``torchrl/envs/custom/mujoco/base.py``): full-batch
draws merged into the reset rows with ``torch.where``, separate ``terminated``/``truncated``,
masked partial resets through ``"_reset"``, a ``torch.Generator`` seeded in ``_set_seed``. The
task itself (dynamics, reward, disturbance, divergence) lives in :class:`SnakeArmCore`, shared
with the Gymnasium env ``snake_rl/SnakeArm-v0``.
"""

from __future__ import annotations

from typing import Optional, Sequence, Union

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from snake_rl.envs.config import SnakeArmConfig
from snake_rl.envs.core import SnakeArmCore
from snake_rl.envs.render import ArmRenderer, RenderConfig, render_frame

INFO_KEYS = ("reward_q", "reward_qd", "reward_tau", "disturbance", "diverged")


def _batch_size(batch_size: Union[int, Sequence[int], torch.Size]) -> int:
    if isinstance(batch_size, int) and not isinstance(batch_size, bool):
        dims = [batch_size]
    else:
        try:
            dims = [int(b) for b in batch_size]
        except TypeError:
            raise ValueError(f"batch_size must be an int or [B], got {batch_size!r}") from None
    if len(dims) != 1 or dims[0] < 1:
        raise ValueError(f"batch_size must be an int >= 1 or a one-element list [B] with B >= 1, got {batch_size!r}")
    return dims[0]


class SnakeEnv(EnvBase):
    """Torque control of an N-link snake arm (``batch_size=[B]`` independent arms).

    ``SnakeEnv(n_links=2, batch_size=[64])`` is the paper's 2-link task (dt = 0.05 s, 200 steps,
    target q = 0, |tau| <= 5 N m, reward weights 7 / 1 / 0) with geared joints, the settings of
    training (``SnakeArmConfig``'s defaults).

    Signature: ``SnakeEnv(*, batch_size=1, device="cpu", dtype=torch.float32, seed=None, config=None,
    **options)``.
    Every option is a field of :class:`~snake_rl.envs.config.SnakeArmConfig`,
    which documents it; a bad value raises ``ValueError`` naming the option. ``config=`` takes a
    ready ``SnakeArmConfig`` instead of the separate options.

    Keys (``n_dof = 2 * n_links``; shapes after the batch dim ``B``):

    * observation spec: ``q`` (n_dof), ``qd`` (n_dof), ``observation`` = concat(q, qd, extras)
      (4 n_links + extras; 8 for 2 links, as in the paper), each name of ``extra_obs``
      (``q_target`` n_dof, ``tip`` 3, ``tip_target`` 3, ``mass_scale`` n, ``length_scale`` n),
      and the info keys ``reward_q``, ``reward_qd``, ``reward_tau`` (1 each; signed parts that
      sum to the reward), ``disturbance`` (n_dof: the torque disturbance applied during the step
      that led here; zeros after a reset), ``diverged`` (1, bool);
    * action: ``action`` (n_dof) joint torques in N m, bounded by ``tau_max``; out-of-bound values
      are clipped and NaN is taken as 0 before use;
    * ``reward`` (1); ``done``, ``terminated`` (= diverged), ``truncated`` (step ``max_steps``).

    Resets: ``reset()`` draws new initial states (and targets / model scales when ranges are
    set) for all rows, a ``"_reset"`` mask only for the masked rows. ``reset(td, set_state=True)``
    with ``q`` and ``qd`` (and optionally ``q_target``) in ``td`` starts from those values (they are
    the ``state_spec``, so this passes a ``TransformedEnv``; ``q_target`` only when in ``extra_obs``).
    """

    batch_locked = True
    _supports_set_state = True

    def __init__(
        self,
        *,
        batch_size: Union[int, Sequence[int]] = 1,
        device: Union[torch.device, str] = "cpu",
        dtype: torch.dtype = torch.float32,
        seed: Optional[int] = None,
        config: Optional[SnakeArmConfig] = None,
        **options,
    ) -> None:
        if config is None:
            config = SnakeArmConfig(**options)
        elif options:
            raise ValueError(f"pass either config= or separate options, not both (got {sorted(options)})")
        B = _batch_size(batch_size)
        try:
            device = torch.device(device)
        except (RuntimeError, TypeError):
            raise ValueError(
                f"device must be a torch device or a string like 'cpu' / 'cuda:0', got {device!r}"
            ) from None
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise ValueError(f"seed must be an integer or None, got {seed!r}")
        super().__init__(device=device, batch_size=torch.Size([B]))
        self.config = config
        self.core = SnakeArmCore(config, B, device=self.device, dtype=dtype, seed=seed)
        self.dtype = dtype
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self.set_seed(seed)
        self._make_specs()

    @property
    def n_links(self) -> int:
        return self.config.n_links

    @property
    def rng(self) -> torch.Generator:
        """The env's ``torch.Generator`` (seeded by ``seed`` / :meth:`set_seed`)."""
        return self.core.rng

    @property
    def dynamics(self):
        """The :class:`~snake_rl.dynamics.SnakeDynamics` in use (per-env scaled when ranges are set)."""
        return self.core.dynamics

    def _make_specs(self) -> None:
        B, nd, dev, dt = self.batch_size[0], self.core.n_dof, self.device, self.dtype
        unb = lambda size: Unbounded(shape=(B, size), dtype=dt, device=dev)  # noqa: E731
        obs = {k: unb(size) for k, size in self.config.obs_sizes().items()}
        obs["observation"] = unb(sum(self.config.obs_sizes().values()))
        for k in ("reward_q", "reward_qd", "reward_tau"):
            obs[k] = unb(1)
        obs["disturbance"] = unb(nd)
        obs["diverged"] = Binary(n=1, shape=(B, 1), dtype=torch.bool, device=dev)
        self.observation_spec = Composite(obs, shape=(B,), device=dev)
        # the state that reset(td, set_state=True) reads; declared so that it passes TransformedEnv
        state_keys = ["q", "qd"] + (["q_target"] if "q_target" in self.config.extra_obs else [])
        self.state_spec = Composite({k: obs[k].clone() for k in state_keys}, shape=(B,), device=dev)
        tau = self.core.tau_max.to(dev)
        self.action_spec = Bounded(low=-tau.expand(B, nd), high=tau.expand(B, nd), shape=(B, nd), dtype=dt, device=dev)
        self.reward_spec = Unbounded(shape=(B, 1), dtype=dt, device=dev)
        flag = lambda: Binary(n=1, shape=(B, 1), dtype=torch.bool, device=dev)  # noqa: E731
        self.full_done_spec = Composite(done=flag(), terminated=flag(), truncated=flag(), shape=(B,), device=dev)

    def _outputs(self) -> dict[str, torch.Tensor]:
        core = self.core
        out = dict(core.observation())
        for k in ("reward_q", "reward_qd", "reward_tau", "diverged"):
            out[k] = core.info[k].unsqueeze(-1)
        out["disturbance"] = core.disturbance
        return out

    def _reset(self, tensordict: Optional[TensorDictBase] = None, **kwargs) -> TensorDictBase:
        mask = None
        state = {}
        if tensordict is not None:
            if "_reset" in tensordict.keys():
                mask = tensordict.get("_reset").reshape(self.batch_size[0], -1).any(-1)
            if kwargs.get("set_state"):
                for k in ("q", "qd", "q_target"):
                    if k in tensordict.keys():
                        state[k] = tensordict.get(k)
                if "q" not in state or "qd" not in state:
                    raise ValueError("reset(td, set_state=True) needs the keys 'q' and 'qd' in td")
        self.core.reset(mask, **state)
        B = self.batch_size[0]
        false = torch.zeros(B, 1, dtype=torch.bool, device=self.device)
        return TensorDict(
            {**self._outputs(), "done": false, "terminated": false.clone(), "truncated": false.clone()},
            batch_size=self.batch_size,
            device=self.device,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        res = self.core.step(tensordict.get("action"))
        return TensorDict(
            {
                **self._outputs(),
                "reward": res["reward"].unsqueeze(-1),
                "done": res["done"].unsqueeze(-1),
                "terminated": res["terminated"].unsqueeze(-1),
                "truncated": res["truncated"].unsqueeze(-1),
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def _set_seed(self, seed: Optional[int]) -> None:
        if seed is not None:
            self.core.seed(seed)

    def render_rows(self, rows: Sequence[int] = (0,), config=None) -> np.ndarray:
        """Frames ``(len(rows), H, W, 3)`` uint8 of the arms in ``rows``: each at its current
        ``q`` with its target posture, time stamp = step count x dt (:mod:`snake_rl.envs.render`)."""
        renderer = ArmRenderer.for_dynamics(self.core.dynamics, config or RenderConfig())
        try:
            return np.stack([render_frame(self.core, int(r), renderer=renderer) for r in rows])
        finally:
            renderer.close()
