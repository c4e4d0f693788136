"""Adam steps from a list of gradients, on a ``torch.optim.Adam(fused=True)``'s own state.

:class:`DirectFusedAdam` applies what ``opt.step()`` applies for a fused Adam with one parameter
group (``torch.optim.adam._fused_adam``: ``step += 1``, then one ``torch._fused_adam_`` call on
all tensors), but takes the gradients as a list instead of reading ``.grad``, and skips
``Optimizer.step``'s Python wrapper (hooks, profiler records, grouping of the tensors by device
and dtype at every call). For the paper's small networks that wrapper cost more than the fused
kernel itself (``docs/benchmarks.md``, "Training throughput against SB3").

The optimiser stays the owner of the state: ``opt.state[p]`` holds the same ``step``, ``exp_avg``
and ``exp_avg_sq`` tensors this class updates in place, so ``opt.state_dict()`` (checkpoints)
sees every step. Call :meth:`rebind` after ``opt.load_state_dict`` (which replaces the state
tensors). The first step, before the optimiser has state, goes through ``opt.step()`` itself, so
the state is created exactly as torch creates it. ``tests/test_agents.py`` checks the result
against ``opt.step()`` over several steps.
"""

from __future__ import annotations

from typing import Sequence

import torch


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
            raise ValueError(f"DirectFusedAdam needs torch.optim.Adam(fused=True), got {type(opt).__name__} "
                             f"with fused={opt.defaults.get('fused')!r}")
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
        self._state_lists = ([s["exp_avg"] for s in states], [s["exp_avg_sq"] for s in states],
                             [s["step"] for s in states])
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
        torch._fused_adam_(self.params, list(grads), exp_avgs, exp_avg_sqs, [], steps, amsgrad=False,
                           lr=g["lr"], beta1=float(beta1), beta2=float(beta2), weight_decay=g["weight_decay"],
                           eps=g["eps"], maximize=False, grad_scale=None, found_inf=None)

    def _first_step(self, grads: Sequence[torch.Tensor]) -> None:
        """The step that creates the optimiser's state: through ``opt.step()`` with ``.grad`` set."""
        for p, grad in zip(self.params, grads):
            p.grad = grad
        self.opt.step()
        for p in self.params:
            p.grad = None
        self._bind()
