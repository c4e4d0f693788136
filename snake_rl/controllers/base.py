"""The common controller interface: batched torch, torque out, saturated at ``tau_max``.

    controller.reset(batch_size)
    tau = controller(state, reference)

``state`` is a dict or TensorDict with ``q``, ``qd`` (B, 2n) (and ``t``); ``reference`` has
``q_ref``, ``qd_ref``, ``qdd_ref`` (B, 2n) and, as a controller needs them, the task-space
``x_ref``, ``xd_ref`` (B, 3). Every controller is a discrete-time law sampled every ``dt``
seconds; its output is clamped to ``[-tau_max, tau_max]`` per coordinate.
"""

from __future__ import annotations

import math
from typing import Optional, Sequence, Union

import torch

#: Default torque saturation (N m) per coordinate: about twice the largest static gravity torque of
#: the project's 10 x 0.1 m x 0.1 kg arm held horizontally (4.9 N m at the base).
DEFAULT_TAU_MAX = 10.0
#: Default control period (s).
DEFAULT_DT = 0.01

FloatOrSeq = Union[float, Sequence[float], torch.Tensor]


def per_joint(
    name: str, value: FloatOrSeq, n_dof: int, *, positive: bool = False, dtype=torch.float64, device="cpu"
) -> torch.Tensor:
    """A (n_dof,) tensor from a float or n_dof values, checked finite and >= 0 (> 0 if ``positive``)."""
    t = torch.as_tensor(value, dtype=dtype, device=device)
    if t.dim() == 0:
        t = t.expand(n_dof).clone()
    if t.shape[-1] != n_dof:
        raise ValueError(f"{name} must be a float or {n_dof} values (one per coordinate), got shape {tuple(t.shape)}")
    bad = (t <= 0) if positive else (t < 0)
    if not bool(torch.isfinite(t).all()) or bool(bad.any()):
        raise ValueError(f"{name} must be finite and {'> 0' if positive else '>= 0'}, got {value!r}")
    return t


class Controller:
    """Base class. Subclasses implement :meth:`compute` (unsaturated torque) and may extend :meth:`reset`.

    Args:
        n_dof: number of coordinates 2n.
        dt: control period in seconds (> 0).
        tau_max: saturation per coordinate, N m (float or n_dof values, > 0; ``math.inf`` for none).
        dtype, device: of the controller's state tensors.
    """

    def __init__(
        self,
        n_dof: int,
        dt: float = DEFAULT_DT,
        tau_max: FloatOrSeq = DEFAULT_TAU_MAX,
        dtype: torch.dtype = torch.float64,
        device: Union[str, torch.device] = "cpu",
    ) -> None:
        if isinstance(n_dof, bool) or not isinstance(n_dof, int) or n_dof < 1:
            raise ValueError(f"n_dof must be an integer >= 1, got {n_dof!r}")
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite float > 0, got {dt!r}")
        self.n_dof, self.dt, self.dtype, self.device = n_dof, float(dt), dtype, torch.device(device)
        tm = torch.as_tensor(tau_max, dtype=dtype, device=self.device)
        if tm.dim() == 0:
            tm = tm.expand(n_dof).clone()
        if tm.shape != (n_dof,) or bool(torch.isnan(tm).any()) or bool((tm <= 0).any()):
            raise ValueError(f"tau_max must be > 0, a float or {n_dof} values, got {tau_max!r}")
        self.tau_max = tm
        self.batch_size: Optional[int] = None

    # -------------------------------------------------------------- interface
    def reset(self, batch_size: int) -> None:
        """Clear the internal state (integrators, networks) for ``batch_size`` parallel envs."""
        if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"batch_size must be an integer >= 1, got {batch_size!r}")
        self.batch_size = batch_size

    def compute(self, state, reference) -> torch.Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    def saturate(self, tau: torch.Tensor) -> torch.Tensor:
        return torch.maximum(torch.minimum(tau, self.tau_max), -self.tau_max)

    def __call__(self, state, reference) -> torch.Tensor:
        if self.batch_size is None:
            raise RuntimeError(f"{type(self).__name__}: call reset(batch_size) before the first step")
        q = state["q"]
        if q.shape != (self.batch_size, self.n_dof):
            raise ValueError(f"state['q'] must have shape ({self.batch_size}, {self.n_dof}), got {tuple(q.shape)}")
        return self.saturate(self.compute(state, reference))

    def _zeros(self, *shape) -> torch.Tensor:
        return torch.zeros(*shape, dtype=self.dtype, device=self.device)


class ControllerStack(Controller):
    """Several controllers side by side in one batch: controller i drives ``sizes[i]`` consecutive rows.

    Lets different controllers share one closed-loop simulation (one batched plant), e.g. to compare
    them on the same trajectory at the cost of one run. ``reset(batch_size)`` needs
    ``batch_size == sum(sizes)``; each part saturates at its own ``tau_max``.
    """

    def __init__(self, controllers, sizes=None) -> None:
        controllers = list(controllers)
        if not controllers:
            raise ValueError("controllers must not be empty")
        sizes = [1] * len(controllers) if sizes is None else [int(s) for s in sizes]
        if len(sizes) != len(controllers) or min(sizes) < 1:
            raise ValueError(f"sizes must give one count >= 1 per controller, got {sizes}")
        first = controllers[0]
        if any(c.n_dof != first.n_dof or c.dt != first.dt for c in controllers):
            raise ValueError("all stacked controllers must have the same n_dof and dt")
        super().__init__(first.n_dof, first.dt, math.inf, first.dtype, first.device)
        self.controllers, self.sizes = controllers, sizes

    def reset(self, batch_size: int) -> None:
        if batch_size != sum(self.sizes):
            raise ValueError(f"batch_size must be sum(sizes) = {sum(self.sizes)}, got {batch_size}")
        super().reset(batch_size)
        for c, n in zip(self.controllers, self.sizes):
            c.reset(n)

    def compute(self, state, reference) -> torch.Tensor:
        out, start = [], 0
        for c, n in zip(self.controllers, self.sizes):
            part = slice(start, start + n)
            sub_state = {k: v[part] for k, v in state.items()}
            sub_ref = {k: v[part] for k, v in reference.items()}
            out.append(c(sub_state, sub_ref))
            start += n
        return torch.cat(out, 0)


__all__ = ["Controller", "ControllerStack", "per_joint", "DEFAULT_TAU_MAX", "DEFAULT_DT"]
