"""Adam steps from a list of gradients, on a ``torch.optim.Adam(fused=True)``'s own state.

:class:`DirectFusedAdam` applies what ``opt.step()`` applies for a fused Adam with one parameter
group (``torch.optim.adam._fused_adam``: ``step += 1``, then one ``torch._fused_adam_`` call on
all tensors), but takes the gradients as a list instead of reading ``.grad``, and skips
``Optimizer.step``'s Python wrapper (hooks, profiler records, grouping of the tensors by device
and dtype at every call). For the paper's small networks that wrapper cost more than the fused
kernel itself (``docs/benchmarks.md``, "Training throughput against SB3").

``torch._fused_adam_`` is a private torch op: :func:`direct_fused_adam_available` checks once per
device type that it exists and steps exactly like ``opt.step()``; where it does not, callers
(:class:`snake_rl.agents.optim.GradientStep`) fall back to ``opt.step()`` of the same fused Adam,
with one warning.

The optimiser stays the owner of the state: ``opt.state[p]`` holds the same ``step``, ``exp_avg``
and ``exp_avg_sq`` tensors this class updates in place, so ``opt.state_dict()`` (checkpoints)
sees every step. Call :meth:`rebind` after ``opt.load_state_dict`` (which replaces the state
tensors). The first step, before the optimiser has state, goes through ``opt.step()`` itself, so
the state is created exactly as torch creates it. ``tests/test_fast_update.py`` checks the result
against ``opt.step()`` over several steps.
"""

from __future__ import annotations

import functools
import warnings
from typing import Sequence

import torch

_OP_NAME = "_fused_adam_"
_FUSED_ADAM_OP = getattr(torch, _OP_NAME, None)  # the private torch op DirectFusedAdam calls (None: absent)
_PROBE_STEPS = 3  # steps of the availability check: the first creates the state, the later ones call the op


class DirectFusedAdam:
    """Adam steps of ``opt`` (a ``torch.optim.Adam`` with ``fused=True``) from gradient lists.

    Args:
        opt: the optimiser; one parameter group, ``amsgrad``, ``maximize``, ``capturable``,
            ``differentiable`` and ``decoupled_weight_decay`` off (``ValueError`` otherwise).
        params: the tensors :meth:`step` receives gradients for, in that order (a subset of the
            group's parameters: ones that never get a gradient, like the actor's action bounds,
            are left out).
    """

    def __init__(self, opt: torch.optim.Optimizer, params: Sequence[torch.Tensor]) -> None:
        if not isinstance(opt, torch.optim.Adam) or not opt.defaults.get("fused"):
            raise ValueError(
                f"DirectFusedAdam needs torch.optim.Adam(fused=True), got {type(opt).__name__} "
                f"with fused={opt.defaults.get('fused')!r}"
            )
        if len(opt.param_groups) != 1:
            raise ValueError(f"DirectFusedAdam needs one parameter group, got {len(opt.param_groups)}")
        group = opt.param_groups[0]
        for flag in ("amsgrad", "maximize", "capturable", "differentiable", "decoupled_weight_decay"):
            if group.get(flag):
                raise ValueError(f"DirectFusedAdam supports Adam with {flag}=False only")
        ids = {id(p) for p in group["params"]}
        if any(id(p) not in ids for p in params):
            raise ValueError("DirectFusedAdam: every tensor in params must be one of the optimiser's parameters")
        self.opt = opt
        self.group = group
        self.params = list(params)
        self._state_lists = None

    def rebind(self) -> None:
        """Re-read the state tensors from ``opt.state`` (after ``opt.load_state_dict``)."""
        self._state_lists = None

    def _bind(self) -> bool:
        states = [self.opt.state.get(p) for p in self.params]
        if any(not s for s in states):
            return False
        self._state_lists = (
            [s["exp_avg"] for s in states],
            [s["exp_avg_sq"] for s in states],
            [s["step"] for s in states],
        )
        return True

    @torch.no_grad()
    def step(self, grads: Sequence[torch.Tensor]) -> None:
        """One Adam step of ``params`` with ``grads`` (one tensor each, same shapes)."""
        if self._state_lists is None and not self._bind():
            self._first_step(grads)
            return
        exp_avgs, exp_avg_sqs, steps = self._state_lists
        g = self.group
        beta1, beta2 = g["betas"]
        torch._foreach_add_(steps, 1)
        _FUSED_ADAM_OP(
            self.params,
            list(grads),
            exp_avgs,
            exp_avg_sqs,
            [],
            steps,
            amsgrad=False,
            lr=g["lr"],
            beta1=float(beta1),
            beta2=float(beta2),
            weight_decay=g["weight_decay"],
            eps=g["eps"],
            maximize=False,
            grad_scale=None,
            found_inf=None,
        )

    def _first_step(self, grads: Sequence[torch.Tensor]) -> None:
        """The step that creates the optimiser's state: through ``opt.step()`` with ``.grad`` set."""
        for p, grad in zip(self.params, grads):
            p.grad = grad
        self.opt.step()
        for p in self.params:
            p.grad = None
        self._bind()


@functools.cache
def direct_fused_adam_available(device_type: str) -> bool:
    """Whether :class:`DirectFusedAdam` works on ``device_type``: ``torch._fused_adam_`` exists and
    a few steps of a small tensor through it equal ``torch.optim.Adam(fused=True).step()``
    bit for bit. Checked once per device type; a failure warns once and returns False."""
    reason = None
    if not callable(_FUSED_ADAM_OP):
        reason = f"torch.{_OP_NAME} does not exist in torch {torch.__version__}"
    else:
        try:
            reason = _probe(torch.device(device_type))
        except (RuntimeError, TypeError, ValueError) as err:  # a changed signature or an unsupported device
            reason = f"torch.{_OP_NAME} failed: {type(err).__name__}: {err}"
    if reason is not None:
        warnings.warn(
            f"{reason}; fused Adam steps go through torch.optim.Adam(fused=True).step() instead "
            "(same result, slower for small networks)",
            RuntimeWarning,
            stacklevel=2,
        )
    return reason is None


def _probe(device: torch.device) -> str | None:
    """None if DirectFusedAdam and ``opt.step()`` give the same parameters and state, else why not."""
    init = torch.linspace(-1.0, 1.0, 6, device=device).reshape(2, 3)
    grads = [torch.linspace(0.5, -0.7, 6, device=device).reshape(2, 3) * (k + 1) for k in range(_PROBE_STEPS)]
    ref, mine = init.clone().requires_grad_(), init.clone().requires_grad_()
    opt_ref, opt_mine = (torch.optim.Adam([p], lr=0.1, weight_decay=0.01, fused=True) for p in (ref, mine))
    direct = DirectFusedAdam(opt_mine, [mine])
    for g in grads:
        ref.grad = g.clone()
        opt_ref.step()
        direct.step([g.clone()])
    s_ref, s_mine = opt_ref.state[ref], opt_mine.state[mine]
    same = torch.equal(ref, mine) and all(torch.equal(s_ref[k], s_mine[k]) for k in ("exp_avg", "exp_avg_sq", "step"))
    return None if same else f"torch.{_OP_NAME} does not step like torch.optim.Adam(fused=True)"
