"""The optimisers of an :class:`snake_rl.agents.Agent` and the one way gradients reach them.

:func:`make_adam` builds ``torch.optim.Adam`` with the kernel ``adam_impl`` (``fused``, ``foreach``,
``loop``); where the device or dtype has no fused kernel it falls back to ``foreach`` with one
warning. :class:`GradientStep` clips (``agent.grad_clip``, ``clip_grad_norm_``'s rule) and applies
gradients to one optimiser, given either as a loss to backpropagate (the TorchRL-loss update) or as
a list of tensors (the fast update): a fused Adam takes the list through :class:`DirectFusedAdam`
when :func:`direct_fused_adam_available` says its private op works, every other optimiser through
``.grad`` and ``opt.step()``.
"""

from __future__ import annotations

import functools
import math
import warnings
from typing import Iterable, Optional, Sequence

import torch

from snake_rl.agents.fused_adam import DirectFusedAdam, direct_fused_adam_available
from snake_rl.options import LR_SCHEDULES

ADAM_IMPLS = ("fused", "foreach", "loop")
DEFAULT_ADAM_IMPL = "fused"  # torch's fused Adam kernel (CPU too, torch 2.13); faster than torch's CPU default,
# the per-tensor loop: docs/benchmarks.md, "Training throughput against SB3"
CLIP_EPS = 1e-6  # clip_grad_norm_'s: scale = max_norm / (total_norm + 1e-6)


def lr_factor(schedule: str, progress: float, end_factor: float) -> float:
    """The learning-rate multiplier at ``progress`` in [0, 1] of the run (clamped): 1 for ``constant``,
    ``1 + (end - 1) p`` for ``linear``, ``end + (1 - end) (1 + cos(pi p)) / 2`` for ``cosine``."""
    p = min(max(float(progress), 0.0), 1.0)
    if schedule == "constant":
        return 1.0
    if schedule == "linear":
        return 1.0 + (end_factor - 1.0) * p
    if schedule == "cosine":
        return end_factor + (1.0 - end_factor) * 0.5 * (1.0 + math.cos(math.pi * p))
    raise ValueError(f"agent.lr_schedule must be one of {LR_SCHEDULES}, got {schedule!r}")


@functools.cache
def _warn_once(message: str) -> None:
    warnings.warn(message, RuntimeWarning, stacklevel=3)


def make_adam(params: Iterable[torch.Tensor], lr: float, impl: str = DEFAULT_ADAM_IMPL) -> torch.optim.Adam:
    """``torch.optim.Adam(params, lr)`` with the kernel ``impl``: ``fused``, ``foreach`` or ``loop``
    (one tensor at a time). The three compute the same Adam step (up to rounding). ``fused`` on a
    device or dtype torch has no fused kernel for gives ``foreach`` (one warning per process)."""
    if impl not in ADAM_IMPLS:
        raise ValueError(f"adam_impl must be one of {ADAM_IMPLS}, got {impl!r}")
    params = list(params)
    if impl == "fused":
        try:
            return torch.optim.Adam(params, lr=lr, fused=True)
        except RuntimeError as err:  # torch: "`fused=True` requires all the params to be ... supported devices"
            _warn_once(f"fused Adam is not available here ({err}); using foreach Adam instead")
            impl = "foreach"
    return torch.optim.Adam(params, lr=lr, foreach=impl == "foreach")


class GradientStep:
    """Clip-and-step of one optimiser.

    Args:
        opt: the optimiser.
        params: the tensors :meth:`from_grads` receives gradients for, in that order (the fast
            update's; a subset of ``opt``'s parameters). None: all of ``opt``'s parameters, stepped
            from their ``.grad`` (:meth:`from_loss` only).
        grad_clip: the largest total gradient norm (``agent.grad_clip``); None: no clipping.
    """

    def __init__(
        self,
        opt: torch.optim.Optimizer,
        params: Optional[Sequence[torch.Tensor]] = None,
        grad_clip: Optional[float] = None,
    ) -> None:
        self.opt = opt
        self.grad_clip = None if grad_clip is None else float(grad_clip)
        self.params = [p for g in opt.param_groups for p in g["params"]] if params is None else list(params)
        self._direct = None
        if (
            params is not None
            and isinstance(opt, torch.optim.Adam)
            and opt.defaults.get("fused")
            and self.params
            and direct_fused_adam_available(self.params[0].device.type)
        ):
            self._direct = DirectFusedAdam(opt, self.params)

    @property
    def direct(self) -> bool:
        """Whether :meth:`from_grads` steps through :class:`DirectFusedAdam` (else ``opt.step()``)."""
        return self._direct is not None

    def from_loss(self, loss: torch.Tensor) -> None:
        """Backpropagate ``loss`` into ``.grad``, clip, step."""
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self._step_from_grad()

    def from_grads(self, grads: list[torch.Tensor]) -> None:
        """Clip and apply ``grads`` (one per tensor of ``params``, same order); may scale them in place."""
        # torch 2.13's fused CPU Adam misreads non-contiguous gradients (autograd returns transposed ones
        # for FastTD3Update's batched weights; caught by test_fast_td3_update_matches_the_torchrl_loss_path)
        grads = [g.contiguous() for g in grads]
        if self._direct is None:
            for p, g in zip(self.params, grads):
                p.grad = g
            self._step_from_grad()
            return
        if self.grad_clip is not None:
            total = torch.nn.utils.get_total_norm(grads)
            torch._foreach_mul_(grads, torch.clamp(self.grad_clip / (total + CLIP_EPS), max=1.0))
        self._direct.step(grads)

    def _step_from_grad(self) -> None:
        if self.grad_clip is not None:
            torch.nn.utils.clip_grad_norm_(self.params, self.grad_clip)
        self.opt.step()

    def rebind(self) -> None:
        """Re-read the optimiser's state tensors (after ``opt.load_state_dict``)."""
        if self._direct is not None:
            self._direct.rebind()
