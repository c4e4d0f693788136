"""The Fireworks Algorithm (FWA, Tan and Zhu 2010) and its enhanced variant (EFWA, Zheng et al. 2013).

:func:`fwa_minimize` minimises ``f`` over the box [lower, upper]^D; ``f`` takes a batch
(P, D) of candidates and returns (P,) fitness values, and every generation's sparks are
evaluated in one call. One generation, for n fireworks x_i with fitness y_i
(y_max, y_min the worst and best; eps the machine epsilon)::

    sparks   s_i = m (y_max - y_i + eps) / (sum_j (y_max - y_j) + eps),
             then round(a m) if s_i < a m, round(b m) if s_i > b m, else round(s_i)      (a < b < 1)
    amplitude A_i = A_hat (y_i - y_min + eps) / (sum_j (y_j - y_min) + eps)            (A_hat = amplitude * (upper - lower))
    EFWA:     A_i = max(A_i, A_min(t)),  A_min(t) = A_init - (A_init - A_final) sqrt((2 E - t) t) / E
              (t evaluations used, E = max_evals, A_init / A_final fractions of upper - lower)
    explosion spark of x_i: each coordinate is chosen with probability 1/2 (at least one);
              FWA:  x_k += h,     one h ~ A_i U(-1, 1) for all chosen k
              EFWA: x_k += h_k,   h_k ~ A_i U(-1, 1) per chosen k
    Gaussian spark (m_hat of them, of random fireworks):
              FWA:  x_k *= g, g ~ N(1, 1);   EFWA: x_k += (x_best,k - x_k) g, g ~ N(0, 1)
    out of bounds: FWA: x_k = lower_k + |x_k| mod (upper_k - lower_k)  (modular mapping);
                   EFWA: x_k uniform in [lower_k, upper_k]
    selection: the best of fireworks and sparks survives; the other n - 1
              FWA:  drawn without replacement with probability proportional to R(x) = sum_j ||x - x_j||
              EFWA: drawn uniformly at random (elitism-random selection)
    dynFWA (Zheng, Tan et al. 2014) is EFWA with the core firework's (the best one's) amplitude
    adapted instead of A_min: it starts at amp_init, is multiplied by c_a = 1.2 after a generation
    that improved the best fitness and by c_r = 0.9 otherwise; no Gaussian sparks.

Known property worth stating: the FWA's Gaussian sparks (x *= g) and modular mapping pull
candidates towards the origin, which helps on benchmarks whose optimum is at 0 (Rastrigin, sphere)
and not elsewhere; EFWA removes that bias. The tests use shifted optima for that reason.
How the variants compare on shifted and unshifted benchmarks (``python -m snake_rl.controllers.benchmark
fwa --seeds 3``): ``docs/controllers.md``, "FWA".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Optional

import torch

VARIANTS = ("fwa", "efwa", "dynfwa")


#: dynFWA amplification / reduction factors of the core firework's amplitude.
DYN_AMPLIFY = 1.2
DYN_REDUCE = 0.9


@dataclass
class FWAResult:
    x: torch.Tensor  # (D,) best point found
    f: float  # its fitness
    n_evals: int  # evaluations used
    history: list = field(default_factory=list)  # best fitness after each generation


def _check_box(lower, upper):
    lower = torch.as_tensor(lower, dtype=torch.float64).reshape(-1)
    upper = torch.as_tensor(upper, dtype=torch.float64).reshape(-1)
    if lower.shape != upper.shape or lower.numel() < 1:
        raise ValueError(f"lower and upper must be same-length vectors, got {tuple(lower.shape)}, {tuple(upper.shape)}")
    if not bool(torch.isfinite(lower).all() and torch.isfinite(upper).all()) or bool((upper <= lower).any()):
        raise ValueError("lower and upper must be finite with upper > lower in every coordinate")
    return lower, upper


def fwa_minimize(
    f: Callable[[torch.Tensor], torch.Tensor],
    lower,
    upper,
    n_fireworks: int = 5,
    n_sparks: int = 50,
    a: float = 0.04,
    b: float = 0.8,
    amplitude: float = 0.4,
    n_gaussian: int = 5,
    max_evals: int = 10_000,
    seed: int = 0,
    variant: str = "efwa",
    amp_init: float = 0.3,
    amp_final: float = 1e-6,
    x0: Optional[torch.Tensor] = None,
    callback: Optional[Callable[[int, FWAResult], None]] = None,
) -> FWAResult:
    """Minimise ``f`` with the (E)FWA (module docstring); returns the best point found.

    Args:
        f: maps (P, D) float64 candidates to (P,) fitness (lower is better; NaN counts as +inf).
        lower, upper: (D,) box bounds.
        n_fireworks: n (>= 1). n_sparks: m, total explosion sparks per generation (>= n_fireworks).
        a, b: spark-count bounds, 0 < a < b < 1. amplitude: A_hat as a fraction of upper - lower (> 0).
        n_gaussian: Gaussian sparks per generation (>= 0).
        max_evals: evaluation budget including the initial fireworks (>= n_fireworks).
        seed: seed of the algorithm's generator. variant: ``"fwa"``, ``"efwa"`` or ``"dynfwa"``.
        amp_init, amp_final: EFWA minimum-amplitude schedule, fractions of upper - lower
            (dynFWA: amp_init is the core firework's initial amplitude).
        x0: optional (k, D) or (D,) points used as the first k initial fireworks (the rest uniform).
        callback: called as ``callback(generation, result_so_far)`` after every generation.
    """
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    if n_fireworks < 1 or n_sparks < n_fireworks or n_gaussian < 0:
        raise ValueError(
            f"need n_fireworks >= 1, n_sparks >= n_fireworks, n_gaussian >= 0; got "
            f"{n_fireworks}, {n_sparks}, {n_gaussian}"
        )
    if not 0 < a < b < 1:
        raise ValueError(f"need 0 < a < b < 1, got a={a}, b={b}")
    if not amplitude > 0 or not amp_init >= amp_final >= 0:
        raise ValueError(f"need amplitude > 0 and amp_init >= amp_final >= 0, got {amplitude}, {amp_init}, {amp_final}")
    if max_evals < n_fireworks:
        raise ValueError(f"max_evals ({max_evals}) must be >= n_fireworks ({n_fireworks})")
    lower, upper = _check_box(lower, upper)
    D, span = lower.numel(), upper - lower
    g = torch.Generator().manual_seed(int(seed))
    eps = torch.finfo(torch.float64).eps
    efwa = variant in ("efwa", "dynfwa")
    dyn = variant == "dynfwa"
    core_amp = amp_init
    if dyn:
        n_gaussian = 0

    def evaluate(x: torch.Tensor) -> torch.Tensor:
        y = torch.as_tensor(f(x), dtype=torch.float64).reshape(-1)
        if y.shape[0] != x.shape[0]:
            raise ValueError(f"f must return one fitness per candidate: got {y.shape[0]} for {x.shape[0]}")
        return torch.nan_to_num(y, nan=math.inf)

    def uniform(n: int) -> torch.Tensor:
        return lower + span * torch.rand(n, D, generator=g, dtype=torch.float64)

    def repair(x: torch.Tensor) -> torch.Tensor:
        out = (x < lower) | (x > upper)
        if not bool(out.any()):
            return x
        if efwa:
            fix = uniform(x.shape[0])
        else:
            fix = lower + torch.remainder(x.abs(), span)
        return torch.where(out, fix, x)

    def choose_dims(n: int) -> torch.Tensor:
        mask = torch.rand(n, D, generator=g) < 0.5
        none = ~mask.any(-1)
        if bool(none.any()):
            mask[none, torch.randint(D, (int(none.sum()),), generator=g)] = True
        return mask

    fireworks = uniform(n_fireworks)
    if x0 is not None:
        x0 = torch.as_tensor(x0, dtype=torch.float64).reshape(-1, D)[:n_fireworks]
        fireworks[: x0.shape[0]] = x0.clamp(lower, upper)
    fit = evaluate(fireworks)
    evals = n_fireworks
    best_i = int(fit.argmin())
    result = FWAResult(fireworks[best_i].clone(), float(fit[best_i]), evals, [float(fit[best_i])])
    gen = 0
    while evals < max_evals:
        gen += 1
        finite = torch.isfinite(fit)  # a diverged firework counts as the worst finite one
        worst = fit[finite].max() if bool(finite.any()) else torch.tensor(0.0, dtype=torch.float64)
        fin = torch.where(finite, fit, worst)
        y_max, y_min = fin.max(), fin.min()
        s = n_sparks * (y_max - fin + eps) / ((y_max - fin).sum() + eps)
        s = torch.where(
            s < a * n_sparks,
            torch.tensor(round(a * n_sparks), dtype=s.dtype),
            torch.where(s > b * n_sparks, torch.tensor(round(b * n_sparks), dtype=s.dtype), s.round()),
        )
        counts = s.long().clamp_min(1)
        amp = amplitude * (fin - y_min + eps) / ((fin - y_min).sum() + eps)  # (n,) fraction of the span
        if dyn:
            amp[int(fin.argmin())] = core_amp
        elif efwa:
            a_min = amp_init - (amp_init - amp_final) * math.sqrt(max(0.0, (2 * max_evals - evals) * evals)) / max_evals
            amp = amp.clamp_min(a_min)
        sparks = []
        for i in range(n_fireworks):
            k = int(counts[i])
            mask = choose_dims(k)
            if efwa:
                h = 2 * torch.rand(k, D, generator=g, dtype=torch.float64) - 1
            else:
                h = (2 * torch.rand(k, 1, generator=g, dtype=torch.float64) - 1).expand(k, D)
            sparks.append(fireworks[i] + mask * h * (amp[i] * span))
        if n_gaussian:
            src = fireworks[torch.randint(n_fireworks, (n_gaussian,), generator=g)]
            mask = choose_dims(n_gaussian)
            if efwa:
                e = torch.randn(n_gaussian, 1, generator=g, dtype=torch.float64)
                best = fireworks[int(fit.argmin())]
                sparks.append(torch.where(mask, src + (best - src) * e, src))
            else:
                e = 1 + torch.randn(n_gaussian, 1, generator=g, dtype=torch.float64)
                sparks.append(torch.where(mask, src * e, src))
        cand = repair(torch.cat(sparks, 0))
        cand = cand[: max_evals - evals]
        cf = evaluate(cand)
        evals += cand.shape[0]
        pool, pf = torch.cat([fireworks, cand], 0), torch.cat([fit, cf], 0)
        best_i = int(pf.argmin())
        rest = torch.cat([torch.arange(best_i), torch.arange(best_i + 1, pool.shape[0])])
        k = min(n_fireworks - 1, rest.numel())
        if efwa:
            pick = rest[torch.randperm(rest.numel(), generator=g)[:k]]
        else:
            dist = torch.cdist(pool[rest], pool).sum(-1)
            pick = rest[torch.multinomial(dist + eps, k, replacement=False, generator=g)] if k else rest[:0]
        idx = torch.cat([torch.tensor([best_i]), pick])
        fireworks, fit = pool[idx], pf[idx]
        improved = float(pf[best_i]) < result.f
        core_amp *= DYN_AMPLIFY if improved else DYN_REDUCE
        if improved:
            result.x, result.f = pool[best_i].clone(), float(pf[best_i])
        result.n_evals = evals
        result.history.append(result.f)
        if callback is not None:
            callback(gen, result)
    return result


def sphere(x: torch.Tensor, shift: float = 0.0) -> torch.Tensor:
    """sum_k (x_k - shift)^2, minimum 0 at x = shift."""
    return ((x - shift) ** 2).sum(-1)


def rastrigin(x: torch.Tensor, shift: float = 0.0) -> torch.Tensor:
    """10 D + sum_k (z_k^2 - 10 cos(2 pi z_k)), z = x - shift; minimum 0 at x = shift."""
    z = x - shift
    return 10 * z.shape[-1] + (z * z - 10 * torch.cos(2 * math.pi * z)).sum(-1)


__all__ = ["fwa_minimize", "FWAResult", "VARIANTS", "sphere", "rastrigin"]
