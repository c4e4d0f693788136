"""The set of desired tip trajectories of a database: the paper's circle plus N seeded varied ones.

:func:`make_trajectory_set` returns ``(trajectories, names, params)``: trajectory 0 is the paper's
circle (centre (0, 0.65, 0), radius 0.3 m, 100 s per revolution) when ``include_circle``; then
``n_varied`` trajectories whose kinds are split by ``mix`` (weights; largest-remainder rounding, in
the order of ``mix``) and whose parameters are drawn from one ``torch.Generator`` seeded by
``seed``. Trajectory 0 is named ``"paper_circle"``, the others by their kind:

* ``random_spline``: :class:`~snake_rl.trajectories.RandomSpline` (a Catmull-Rom spline through
  random points in a shell around the base; its own seed is drawn from the generator);
* ``circle`` / ``ellipse`` / ``lissajous`` / ``figure_eight``: centre height in ``center_y``,
  horizontal centre offset up to ``center_offset``, size in ``size`` (radius, semi-axes or
  amplitudes), plane from ``planes``, period in ``period``, random phase and direction;
* ``helix``: as a circle in the xz plane, rising by ``helix_pitch`` metres per revolution.

Each drawn trajectory is checked with :meth:`~snake_rl.trajectories.Trajectory.check_reachable`
against ``reach_margin * reach`` over ``duration`` (and the floor ``y >= floor``); an unreachable
draw is redrawn, up to ``max_tries`` times.

The options (:class:`TrajectorySetConfig`, :data:`KINDS`, :data:`PLANES`) are defined in the
torch-free :mod:`snake_rl.trajectories.set_config` and re-exported here.
"""

from __future__ import annotations

import math
from typing import Optional

import torch

from snake_rl.trajectories import (
    Circle,
    Ellipse,
    FigureEight,
    Helix,
    Lissajous,
    RandomSpline,
    Trajectory,
    paper_circle,
)
from snake_rl.trajectories.set_config import KINDS, PLANES, TrajectorySetConfig


def split_counts(n: int, mix: dict) -> dict[str, int]:
    """Split ``n`` over the kinds of ``mix`` in proportion to the weights (largest remainder)."""
    total = float(sum(mix.values()))
    raw = {k: n * w / total for k, w in mix.items()}
    counts = {k: int(math.floor(v)) for k, v in raw.items()}
    rest = n - sum(counts.values())
    for k in sorted(raw, key=lambda k: (counts[k] - raw[k], list(mix).index(k)))[:rest]:
        counts[k] += 1
    return counts


def _uniform(g: torch.Generator, lo: float, hi: float) -> float:
    return float(lo + (hi - lo) * torch.rand((), generator=g, dtype=torch.float64))


def _choice(g: torch.Generator, options):
    return options[int(torch.randint(len(options), (), generator=g))]


def _draw(
    kind: str, cfg: TrajectorySetConfig, g: torch.Generator, reach: float, duration: float
) -> tuple[Trajectory, dict]:
    if kind == "random_spline":
        p = {
            "seed": int(torch.randint(2**31 - 1, (), generator=g)),
            "knot_dt": cfg.spline_knot_dt,
            "max_step": cfg.spline_max_step,
            "duration": duration,
            "reach": reach,
        }
        return RandomSpline(**p), p
    az = _uniform(g, 0.0, 2 * math.pi)
    off = cfg.center_offset * math.sqrt(_uniform(g, 0.0, 1.0))
    center = (off * math.cos(az), _uniform(g, *cfg.center_y), -off * math.sin(az))
    size = _uniform(g, *cfg.size)
    second = size * _uniform(g, *cfg.aspect)
    p = {
        "center": center,
        "period": _uniform(g, *cfg.period),
        "phase": _uniform(g, 0.0, 2 * math.pi),
        "direction": _choice(g, (1, -1)),
    }
    if kind == "helix":
        p.update(radius=size, pitch=_uniform(g, *cfg.helix_pitch), plane="xz", duration=duration)
        return Helix(**p), p
    p["plane"] = _choice(g, tuple(cfg.planes))
    if kind == "circle":
        p["radius"] = size
        return Circle(**p), p
    if kind == "ellipse":
        p["semi_axes"] = (size, second)
        return Ellipse(**p), p
    if kind == "lissajous":
        p.update(
            amplitudes=(size, second),
            freqs=(int(torch.randint(1, 4, (), generator=g)), int(torch.randint(1, 4, (), generator=g))),
            delta=_uniform(g, 0.0, math.pi),
        )
        return Lissajous(**p), p
    if kind == "figure_eight":
        p["amplitudes"] = (size, second)
        return FigureEight(**p), p
    raise ValueError(f"unknown trajectory kind {kind!r}; allowed {list(KINDS)}")


def make_trajectory_set(
    n_varied: int, reach: float, duration: float, seed: int = 0, config: Optional[TrajectorySetConfig] = None
) -> tuple[list[Trajectory], list[str], list[dict]]:
    """``(trajectories, names, params)``: the circle (if included) and ``n_varied`` drawn trajectories.

    Args:
        n_varied: number of varied trajectories (>= 0).
        reach: the arm's reach (m, > 0).
        duration: the simulated time (s, > 0) over which every trajectory must be reachable.
        seed: seed of the parameter draws.
        config: composition and ranges (default :class:`TrajectorySetConfig`).
    """
    cfg = config or TrajectorySetConfig()
    cfg.validate()
    if isinstance(n_varied, bool) or not isinstance(n_varied, int) or n_varied < 0:
        raise ValueError(f"n_trajectories must be an integer >= 0, got {n_varied!r}")
    if not reach > 0 or not duration > 0:
        raise ValueError(f"reach and duration must be > 0, got {reach!r}, {duration!r}")
    trajs, names, params = [], [], []
    if cfg.include_circle:
        trajs.append(paper_circle().check_reachable(reach, margin=cfg.reach_margin, horizon=duration))
        names.append("paper_circle")
        params.append({"paper": True})
    g = torch.Generator().manual_seed(int(seed))
    for kind, count in split_counts(n_varied, cfg.mix).items():
        for _ in range(count):
            for attempt in range(cfg.max_tries):
                tr, p = _draw(kind, cfg, g, reach, duration)
                try:
                    tr.check_reachable(reach, margin=cfg.reach_margin, floor=cfg.floor, horizon=duration)
                    break
                except ValueError as exc:
                    last = exc
            else:
                raise ValueError(
                    f"trajectories: no reachable {kind} in {cfg.max_tries} draws "
                    f"(reach {reach} m, margin {cfg.reach_margin}); last: {last}"
                )
            trajs.append(tr)
            names.append(kind)
            params.append(p)
    if not trajs:
        raise ValueError("the trajectory set is empty: set n_trajectories >= 1 or include_circle=true")
    return trajs, names, params


__all__ = ["KINDS", "PLANES", "TrajectorySetConfig", "split_counts", "make_trajectory_set"]
