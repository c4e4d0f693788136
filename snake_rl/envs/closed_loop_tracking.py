"""Residual RL in closed loop (the paper's "continuous learning"): the corrector acts on the running robot.

:class:`ClosedLoopTrackingEnv` is a batched TorchRL env, one row per trajectory. One env step is
one set-point sample period (``sample_dt``, e.g. 0.1 s) of the classical controller (the
database's, built on the NOMINAL model) driving the robot (a
:class:`~snake_rl.controllers.plant.Plant`: the controller reads only its encoders, the
observation only its tracker):

* observation (key ``observation``, :func:`residual_observation`): the desired tip now, the
  desired tip ``lookahead`` samples ahead relative to now, the measured tracking error
  ``x_meas - x_des`` now (both divided by ``feature_scale``) and the offset held since the last
  step (divided by ``offset_bound``: with it a memoryless policy can act like an integrator);
* action: in ``[-1, 1]^3``, a set-point offset of ``offset_bound`` x the action (m, ``action="offset"``),
  or a change of the offset by ``increment_bound`` x the action per sample (``"increment"``, the
  offset kept within ``offset_bound``: :func:`next_offset`); the controller's set-point
  is ``x_des(t) + offset`` over the next sample period (the offset held along the path, as
  :func:`~snake_rl.controllers.closed_loop`'s ``setpoint_hold="offset"``);
* reward: ``-|x - x_des|`` at the next sample, ``x`` the tracker's ``x_meas`` (``reward="x_meas"``,
  the default: all a real robot has) or the true tip (``"x_tip"``: simulation only);
  keys ``error`` (measured) and ``tip_error`` (true) carry both;
* an episode: ``samples_per_episode`` steps along one trajectory of the pool (drawn from the
  env's generator), from a start time drawn on the sample grid (``start="random"``) or from 0
  (``"zero"``), starting at rest at the nominal IK of the first point, as ``closed_loop`` does;
  ``truncated`` at its end, never terminated.

Each control period (``control_dt``) runs the same code as ``closed_loop``
(:func:`~snake_rl.controllers.simulate.control_torque`, then
:func:`~snake_rl.controllers.simulate.step_plant`): the
:class:`~snake_rl.kinematics.ReferenceTracker` turns the set-point into joint references, the
controller computes the torque from the plant's delayed readings, the plant steps. A zero action
therefore reproduces the plain controller of ``closed_loop`` / ``compare_methods``.

Batch-locked, seeded ``torch.Generator`` (trajectory picks, start times, tracker noise), partial
resets by ``"_reset"`` masks: the whole batch's simulation objects are reset, then the rows that
were not asked to reset get their previous state back (:func:`merge_rows`).
"""

from __future__ import annotations

from collections import deque
from typing import Callable, Optional, Sequence

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from snake_rl.controllers.compiled import CompiledLoop, check_backend, nan_rows, resolve_backend
from snake_rl.controllers.simulate import control_torque, step_plant
from snake_rl.kinematics import ReferenceTracker, solve_ik
from snake_rl.options import CLOSED_LOOP_ACTIONS, CLOSED_LOOP_REWARDS, CLOSED_LOOP_STARTS


def next_offset(
    action: torch.Tensor, previous: torch.Tensor, kind: str, offset_bound: float, increment_bound: float
) -> torch.Tensor:
    """The set-point offset (m) of an action in ``[-1, 1]^3``: ``offset_bound`` x the action (``"offset"``)
    or the previous offset plus ``increment_bound`` x the action (``"increment"``), clipped to
    ``[-offset_bound, offset_bound]``. The action is in units of its bound so that the critic sees
    it at the scale of its other inputs (in metres, +-3 cm, every ReLU of the critic's action layer
    stayed on one side of its kink: Q was linear in the action and the actor went to the bound)."""
    a = action.clamp(-1.0, 1.0)
    out = offset_bound * a if kind == "offset" else previous + increment_bound * a
    return out.clamp(-offset_bound, offset_bound)


def residual_action_spec(batch: tuple = (), dtype=torch.float32, device="cpu") -> Bounded:
    """The corrector's action box, batch ``batch``: three coordinates in [-1, 1], in units of the
    bound (:func:`apply_action`)."""
    high = torch.ones(*batch, 3, dtype=dtype, device=device)
    return Bounded(low=-high, high=high, shape=(*batch, 3), dtype=dtype, device=device)


def observation_dim(n_lookahead: int) -> int:
    """Length of :func:`residual_observation` with ``n_lookahead`` look-ahead samples."""
    return 9 + 3 * int(n_lookahead)


def residual_observation(
    x_des: torch.Tensor,
    ahead: torch.Tensor,
    x_meas: torch.Tensor,
    offset: torch.Tensor,
    feature_scale: float,
    offset_bound: float,
) -> torch.Tensor:
    """The residual corrector's input ``(B, 9 + 3 L)`` (shared by the env and the closed-loop evaluation).

    Args:
        x_des: (B, 3) desired tip now (m; already of order 1 on this arm).
        ahead: (B, L, 3) desired tip at the look-ahead samples.
        x_meas: (B, 3) the tracker's tip now.
        offset: (B, 3) the offset held since the previous sample.
        feature_scale: metres; the look-ahead displacements and the error are divided by it.
        offset_bound: metres; the offset is divided by it (to [-1, 1]).
    """
    rel = (ahead - x_des.unsqueeze(-2)).flatten(-2) / feature_scale
    return torch.cat([x_des, rel, (x_meas - x_des) / feature_scale, offset / offset_bound], -1)


def _pad(d: deque, n: int) -> list:
    items = list(d)
    return [items[0]] * (n - len(items)) + items


def merge_rows(old, new, keep: torch.Tensor):
    """``old`` where ``keep`` (B,) is true, ``new`` elsewhere, for a state value of a simulation object.

    Tensors whose first dimension is the batch are merged row by row (``None`` on one side counts
    as zeros: a warm start or a missing previous reference); tuples element by element; deques
    (histories) after padding the shorter one at its old end with its oldest entry (a history
    that has not filled yet reads as its first entry, as :class:`~snake_rl.controllers.plant.Plant`
    does). Anything else is the ``new`` value (constants, configuration).
    """
    B = keep.shape[0]
    if isinstance(old, deque) and isinstance(new, deque):
        n = max(len(old), len(new))
        merged = [merge_rows(a, b, keep) for a, b in zip(_pad(old, n), _pad(new, n))]
        return deque(merged, maxlen=new.maxlen)
    if isinstance(old, tuple) and isinstance(new, tuple) and len(old) == len(new):
        return tuple(merge_rows(a, b, keep) for a, b in zip(old, new))
    ref = new if isinstance(new, torch.Tensor) else old
    if not isinstance(ref, torch.Tensor) or ref.dim() == 0 or ref.shape[0] != B:
        return new
    old = torch.zeros_like(ref) if old is None else old
    new = torch.zeros_like(ref) if new is None else new
    if not isinstance(old, torch.Tensor) or old.shape != new.shape:
        return new
    return torch.where(keep.reshape(B, *([1] * (new.dim() - 1))), old, new)


class ClosedLoopTrackingEnv(EnvBase):
    """The closed loop as an MDP for a residual set-point corrector (see the module docstring).

    Args:
        dyn: the NOMINAL ``SnakeDynamics`` (the IK's and the controller's model).
        plant: ``plant(n_rows) -> Plant``, the robot (called once, for ``num_envs`` rows).
        make_controller: ``make_controller(dyn) -> Controller`` with ``dt == control_dt``.
        trajectories: the pool of ``Trajectory`` objects episodes are drawn from.
        duration: seconds each trajectory is defined (and reachable) over; episodes (and their
            look-ahead) stay inside ``[0, duration]``.
        control_dt: the controller's period (s). sample_dt: one env step (s), a multiple of it.
        samples_per_episode: env steps per episode (>= 1).
        lookahead: positive sample counts of the look-ahead points (e.g. ``(1, 5, 10)``).
        offset_bound: metres, the offset's box ``[-b, b]^3`` (> 0).
        action: ``"offset"`` (offset = ``offset_bound`` x action) or ``"increment"`` (offset +=
            ``increment_bound`` x action); the action box is ``[-1, 1]^3`` (:func:`next_offset`).
        increment_bound: metres per sample (> 0), for ``action="increment"``.
        feature_scale: metres (> 0), the scale of the relative observation features.
        reward: ``"x_meas"`` or ``"x_tip"`` (:data:`CLOSED_LOOP_REWARDS`).
        start: ``"random"`` or ``"zero"`` (:data:`CLOSED_LOOP_STARTS`).
        num_envs: B (>= 1). dtype: of the observations and actions (the simulation runs in ``dyn``'s).
        seed: of the env's generator (``None``: a random seed).
        tracker_kw: keyword arguments of the ``ReferenceTracker``.
        backend: ``"auto"``, ``"compiled"`` or ``"torch"``: the control periods of a step run in the
            compiled kernel (:mod:`snake_rl.controllers.compiled`; ``auto``: where it supports the
            loop) or through the torch objects; the same transitions to round-off.
    """

    batch_locked = True

    def __init__(
        self,
        dyn,
        plant: Callable,
        make_controller: Callable,
        trajectories: Sequence,
        duration: float,
        control_dt: float = 0.01,
        sample_dt: float = 0.1,
        samples_per_episode: int = 200,
        lookahead: Sequence[int] = (1, 5, 10),
        offset_bound: float = 0.03,
        action: str = "offset",
        increment_bound: float = 0.002,
        feature_scale: float = 0.01,
        reward: str = "x_meas",
        start: str = "random",
        num_envs: int = 1,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str = "cpu",
        seed: Optional[int] = None,
        tracker_kw: Optional[dict] = None,
        backend: str = "auto",
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.trajectories = list(trajectories)
        if not self.trajectories:
            raise ValueError("trajectories must be a non-empty sequence of Trajectory objects")
        if reward not in CLOSED_LOOP_REWARDS:
            raise ValueError(f"reward must be one of {CLOSED_LOOP_REWARDS}, got {reward!r}")
        if start not in CLOSED_LOOP_STARTS:
            raise ValueError(f"start must be one of {CLOSED_LOOP_STARTS}, got {start!r}")
        if action not in CLOSED_LOOP_ACTIONS:
            raise ValueError(f"action must be one of {CLOSED_LOOP_ACTIONS}, got {action!r}")
        for name, v in (
            ("offset_bound", offset_bound),
            ("increment_bound", increment_bound),
            ("feature_scale", feature_scale),
        ):
            if not (isinstance(v, (int, float)) and v > 0):
                raise ValueError(f"{name} must be a float > 0 (m), got {v!r}")
        self.lookahead = [int(h) for h in lookahead]
        if not self.lookahead or any(h < 1 for h in self.lookahead):
            raise ValueError(f"lookahead must be a non-empty list of integers >= 1 (samples), got {lookahead!r}")
        every = sample_dt / control_dt
        if not (every >= 1 and abs(every - round(every)) < 1e-6 * every):
            raise ValueError(
                f"sample_dt ({sample_dt}) must be a positive integer multiple of control_dt ({control_dt})"
            )
        self.every = int(round(every))
        if isinstance(samples_per_episode, bool) or not isinstance(samples_per_episode, int) or samples_per_episode < 1:
            raise ValueError(f"samples_per_episode must be an integer >= 1, got {samples_per_episode!r}")
        self.n_starts = int(round(duration / sample_dt)) - samples_per_episode - max(self.lookahead) + 1
        if self.n_starts < 1:
            raise ValueError(
                f"samples_per_episode ({samples_per_episode}) + the largest lookahead ({max(self.lookahead)}) samples "
                f"of {sample_dt} s must fit in the trajectories' {duration} s"
            )
        self.dyn, self.control_dt, self.sample_dt = dyn, float(control_dt), float(sample_dt)
        self.samples_per_episode = samples_per_episode
        self.offset_bound, self.feature_scale = float(offset_bound), float(feature_scale)
        self.action_kind, self.increment_bound = action, float(increment_bound)
        self.reward_source, self.start, self.num_envs, self.dtype = reward, start, num_envs, dtype
        self.plant = plant(num_envs)
        self.controller = make_controller(dyn)
        if abs(getattr(self.controller, "dt", float("nan")) - self.control_dt) > 1e-12:
            raise ValueError(f"controller.dt ({getattr(self.controller, 'dt', None)}) must equal control_dt")
        self.tracker = ReferenceTracker(dyn, self.control_dt, **(tracker_kw or {}))
        self.backend = resolve_backend(check_backend(backend), dyn, self.controller, self.plant)
        self._loop: Optional[CompiledLoop] = None
        self._sim_kw = dict(dtype=dyn.dtype, device=dyn.device)
        n_ctrl = samples_per_episode * self.every
        self._ctrl_times = torch.arange(n_ctrl + 1, **self._sim_kw) * self.control_dt
        self._ahead_times = (
            torch.arange(samples_per_episode + 1, **self._sim_kw).unsqueeze(-1)
            + torch.tensor(self.lookahead, **self._sim_kw)
        ) * self.sample_dt  # (N + 1, L)
        B = num_envs
        z3 = torch.zeros(B, 3, **self._sim_kw)
        self._traj = torch.zeros(B, dtype=torch.long)
        self._t0 = torch.zeros(B, **self._sim_kw)
        self._count = torch.zeros(B, dtype=torch.long)
        self._offset, self._x_meas, self._x_tip = z3, z3.clone(), z3.clone()
        self._X = self._XD = self._ahead = None
        self.rng: Optional[torch.Generator] = None
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self.set_seed(seed)
        self._make_specs()

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        b, dev, dt = self.num_envs, self.device, self.dtype
        self.observation_spec = Composite(
            observation=Unbounded(shape=(b, observation_dim(len(self.lookahead))), dtype=dt, device=dev),
            error=Unbounded(shape=(b, 1), dtype=dt, device=dev),
            tip_error=Unbounded(shape=(b, 1), dtype=dt, device=dev),
            shape=(b,),
            device=dev,
        )
        self.action_spec = residual_action_spec((b,), dt, dev)
        self.reward_spec = Unbounded(shape=(b, 1), dtype=dt, device=dev)
        flag = dict(n=1, shape=(b, 1), dtype=torch.bool, device=dev)
        self.full_done_spec = Composite(
            done=Binary(**flag), terminated=Binary(**flag), truncated=Binary(**flag), shape=(b,), device=dev
        )

    # ------------------------------------------------------------------ simulation
    def _paths(self, traj: torch.Tensor, t0: torch.Tensor):
        """Desired positions / velocities at the control times and the look-ahead points of each row."""
        X, XD, A = [], [], []
        for i, t in zip(traj.tolist(), t0.tolist()):
            tr = self.trajectories[i]
            X.append(tr.positions(self._ctrl_times + t))
            XD.append(tr.velocities(self._ctrl_times + t))
            A.append(tr.positions((self._ahead_times + t).reshape(-1)).reshape(*self._ahead_times.shape, 3))
        return tuple(torch.stack(v).to(**self._sim_kw) for v in (X, XD, A))

    def _measure(self) -> None:
        self._x_tip = self.plant.tip_position()
        self._x_meas = self.plant.measure_tip(self.rng)

    def _outputs(self, rewarded: bool, done: torch.Tensor) -> TensorDictBase:
        """The observation keys at every row's current sample (and the reward of reaching it)."""
        rows = torch.arange(self.num_envs)
        n = self._count.clamp(max=self.samples_per_episode)  # a finished row not reset stays at its end
        x_des, ahead = self._X[rows, n * self.every], self._ahead[rows, n]
        obs = residual_observation(x_des, ahead, self._x_meas, self._offset, self.feature_scale, self.offset_bound)
        e_meas = (self._x_meas - x_des).norm(dim=-1, keepdim=True)
        e_tip = (self._x_tip - x_des).norm(dim=-1, keepdim=True)
        out = {"observation": obs, "error": e_meas, "tip_error": e_tip}
        if rewarded:
            out["reward"] = -(e_meas if self.reward_source == "x_meas" else e_tip)
        out = {k: v.to(device=self.device, dtype=self.dtype) for k, v in out.items()}
        done = done.to(self.device)
        out.update(done=done, terminated=torch.zeros_like(done), truncated=done.clone())
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _restart(self, traj: torch.Tensor, t0: torch.Tensor) -> None:
        """Every row to the start of a new episode (at rest at the nominal IK of its first point)."""
        self._traj, self._t0 = traj, t0
        self._X, self._XD, self._ahead = self._paths(traj, t0)
        q_read = solve_ik(self.dyn, self._X[:, 0]).q
        self.plant.reset(q_read, self.control_dt)
        self.tracker.reset(q_read)
        self.controller.reset(self.num_envs)
        self._count = torch.zeros_like(self._count)
        self._offset = torch.zeros_like(self._offset)
        self._measure()

    def _state_holders(self) -> dict:
        return {"plant": self.plant, "tracker": self.tracker, "controller": self.controller}

    def _reset(self, tensordict: Optional[TensorDictBase] = None, **kwargs) -> TensorDictBase:
        B = self.num_envs
        traj = torch.randint(len(self.trajectories), (B,), generator=self.rng)
        k0 = torch.randint(self.n_starts, (B,), generator=self.rng) if self.start == "random" else torch.zeros(B)
        t0 = k0.to(self._sim_kw["dtype"]) * self.sample_dt
        mask = None
        if tensordict is not None and "_reset" in tensordict.keys() and self._X is not None:
            mask = tensordict.get("_reset").reshape(B).to("cpu")
            mask = None if bool(mask.all()) else mask
        keep = None if mask is None else ~mask
        before = {}
        if keep is not None:  # the rows not asked to reset get their state back afterwards
            before = {name: dict(vars(obj)) for name, obj in self._state_holders().items()}
            before["env"] = {k: getattr(self, k) for k in self._ENV_STATE}
        self._restart(traj, t0)
        if keep is not None:
            for name, obj in {**self._state_holders(), "env": self}.items():
                for key, old in before[name].items():
                    setattr(obj, key, merge_rows(old, getattr(obj, key), keep))
        return self._outputs(False, torch.zeros(B, 1, dtype=torch.bool))

    _ENV_STATE = ("_traj", "_t0", "_count", "_offset", "_x_meas", "_x_tip", "_X", "_XD", "_ahead")

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        a = tensordict.get("action").to(**self._sim_kw)
        self._offset = next_offset(a, self._offset, self.action_kind, self.offset_bound, self.increment_bound)
        rows = torch.arange(self.num_envs)
        dist = torch.zeros(self.num_envs, self.dyn.n_dof, **self._sim_kw)
        last = self._X.shape[1] - 1
        if self.backend == "compiled":
            self._step_compiled(rows, dist, last)
        else:
            self._step_torch(rows, dist, last)
        self._count = self._count + 1
        self._measure()
        return self._outputs(True, (self._count >= self.samples_per_episode).unsqueeze(-1))

    def _step_torch(self, rows: torch.Tensor, dist: torch.Tensor, last: int) -> None:
        for j in range(self.every):
            k = (self._count * self.every + j).clamp(max=last)  # each row's control step inside its episode
            x_des, xd_des = self._X[rows, k], self._XD[rows, k]
            t = self._t0 + k.to(self._t0) * self.control_dt
            tau, _ = control_torque(self.tracker, self.plant, self.controller, x_des + self._offset, xd_des, t)
            step_plant(self.plant, tau, dist)

    def _step_compiled(self, rows: torch.Tensor, dist: torch.Tensor, last: int) -> None:
        """The step's control periods in one kernel call on the objects' state (pulled, run, pushed)."""
        k = (self._count.unsqueeze(-1) * self.every + torch.arange(self.every)).clamp(max=last)  # (B, every)
        X = self._X[rows.unsqueeze(-1), k].numpy()
        XD = self._XD[rows.unsqueeze(-1), k].numpy()
        if self._loop is None:  # its constants once; the state from the objects at every step
            self._loop = CompiledLoop(self.dyn, self.controller, self.plant, self.tracker, self.num_envs)
        else:
            self._loop.pull()
        loop = self._loop
        held = np.ascontiguousarray(self._offset.numpy())
        _, _, bad_at = loop.run(X, XD, held, loop.K.HOLD_OFFSET, dist.numpy(), self.every)
        loop.push()
        j, bad = nan_rows(bad_at)
        if j >= 0:
            raise FloatingPointError(f"closed loop diverged: non-finite joint state in batch rows {bad}")

    def _set_seed(self, seed: Optional[int]) -> None:
        if seed is None:
            return
        self.rng = torch.Generator().manual_seed(int(seed))


__all__ = [
    "ClosedLoopTrackingEnv",
    "residual_observation",
    "observation_dim",
    "residual_action_spec",
    "merge_rows",
    "CLOSED_LOOP_REWARDS",
    "CLOSED_LOOP_STARTS",
    "CLOSED_LOOP_ACTIONS",
    "next_offset",
]
