"""Value transforms of the critic (``agent.value_transform``): the critic learns h(Q) instead of Q.

The transformed Bellman target (Pohlen et al. 2018, "Observe and Look Further", Sec. 3.2; the R2D2 /
MuZero value rescaling) is ``y = h(r + discount * h^-1(Q'_h(s', a')))`` with the critic's output
``Q_h`` read in h's units. ``h`` is strictly increasing, so the actor's ``argmax_a Q_h(s, a)`` is
the untransformed critic's, while h compresses the large returns of far-away starts and keeps the
small ones near the target nearly linear: one l2 loss then fits both with comparable absolute
precision (the diagnosis it answers: ``docs/history/2026-12-15-model-based-cheaper-runs.md``, "Why the
learned policy misses the target").

* ``none``: h(x) = x (the paper's).
* ``sqrt``: h(x) = sign(x) (sqrt(|x| + 1) - 1) + eps x, eps = :data:`SQRT_EPS` (Pohlen et al.'s 1e-2
  is their Atari choice; 1e-3 is R2D2's), with its closed-form inverse.
* ``symlog``: h(x) = sign(x) log(1 + |x|) (DreamerV3), inverse sign(x) (exp(|x|) - 1).
"""

from __future__ import annotations

from typing import Callable

import torch

from snake_rl.options import VALUE_TRANSFORM_NAMES

#: The linear term of the ``sqrt`` transform (R2D2's value; it keeps h invertible with a Lipschitz inverse).
SQRT_EPS = 1e-3


def _sqrt(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * (torch.sqrt(x.abs() + 1.0) - 1.0) + SQRT_EPS * x


def _sqrt_inv(y: torch.Tensor) -> torch.Tensor:
    e = SQRT_EPS
    return torch.sign(y) * (((torch.sqrt(1.0 + 4.0 * e * (y.abs() + 1.0 + e)) - 1.0) / (2.0 * e)) ** 2 - 1.0)


def _symlog(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * torch.log1p(x.abs())


def _symlog_inv(y: torch.Tensor) -> torch.Tensor:
    return torch.sign(y) * torch.expm1(y.abs())


def _identity(x: torch.Tensor) -> torch.Tensor:
    return x


#: ``agent.value_transform`` -> (h, h^-1), by the names of :data:`snake_rl.options.VALUE_TRANSFORM_NAMES`.
VALUE_TRANSFORMS: dict[str, tuple[Callable[[torch.Tensor], torch.Tensor], Callable[[torch.Tensor], torch.Tensor]]] = (
    dict(zip(VALUE_TRANSFORM_NAMES, ((_identity, _identity), (_sqrt, _sqrt_inv), (_symlog, _symlog_inv)), strict=True))
)
