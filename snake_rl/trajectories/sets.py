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
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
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

KINDS = ("random_spline", "circle", "ellipse", "lissajous", "figure_eight", "helix")
PLANES = ("xz", "xy", "yz")


@dataclass
class TrajectorySetConfig:
    """Composition and parameter ranges of the varied trajectories (all lengths in m, times in s).

    Args:
        include_circle: make trajectory 0 the paper's circle.
        mix: ``{kind: weight}`` with kinds from :data:`KINDS`, weights >= 0, not all 0.
        center_y: (low, high) height of a curve's centre.
        center_offset: largest horizontal distance of a curve's centre from the y axis (>= 0).
        size: (low, high) radius / semi-axis / amplitude (> 0).
        aspect: (low, high) ratio of the second semi-axis / amplitude to the first, in (0, 1].
        period: (low, high) seconds per revolution (> 0).
        planes: planes to choose from (:data:`PLANES`).
        helix_pitch: (low, high) rise per revolution of a helix.
        spline_knot_dt: seconds between the control points of a random spline (> 0).
        spline_max_step: largest distance between consecutive spline control points (> 0).
        reach_margin: usable fraction of the arm's reach, in (0, 1].
        floor: lowest allowed tip height (None: no floor).
        max_tries: draws per trajectory before giving up (>= 1).
    """

    include_circle: bool = True
    mix: dict = field(
        default_factory=lambda: {
            "random_spline": 0.5,
            "circle": 0.1,
            "ellipse": 0.1,
            "lissajous": 0.1,
            "figure_eight": 0.1,
            "helix": 0.1,
        }
    )
    center_y: tuple = (0.45, 0.75)
    center_offset: float = 0.1
    size: tuple = (0.1, 0.3)
    aspect: tuple = (0.4, 1.0)
    period: tuple = (50.0, 100.0)
    planes: tuple = PLANES
    helix_pitch: tuple = (-0.1, 0.1)
    spline_knot_dt: float = 10.0
    spline_max_step: float = 0.25
    reach_margin: float = 0.9
    floor: Optional[float] = 0.05
    max_tries: int = 50

    @classmethod
    def from_dict(cls, d: Optional[dict]) -> TrajectorySetConfig:
        d = dict(d or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"trajectories: unknown keys {unknown}; allowed {sorted(known)}")
        for key in ("center_y", "size", "aspect", "period", "planes", "helix_pitch"):
            if key in d and d[key] is not None:
                d[key] = tuple(d[key])
        if "mix" in d:
            d["mix"] = dict(d["mix"])
        cfg = cls(**d)
        cfg.validate()
        return cfg

    def validate(self) -> None:
        bad = sorted(set(self.mix) - set(KINDS))
        if bad:
            raise ValueError(f"trajectories.mix: unknown kinds {bad}; allowed {list(KINDS)}")
        if (
            any(not (isinstance(w, (int, float)) and w >= 0) for w in self.mix.values())
            or not sum(self.mix.values()) > 0
        ):
            raise ValueError(f"trajectories.mix: weights must be >= 0 and not all 0, got {self.mix}")
        for name, lo_min in (("center_y", -math.inf), ("size", 0.0), ("period", 0.0), ("helix_pitch", -math.inf)):
            lo, hi = _pair(name, getattr(self, name))
            if not lo_min <= lo <= hi or (lo_min == 0.0 and lo <= 0):
                raise ValueError(
                    f"trajectories.{name}: need low <= high{' and low > 0' if lo_min == 0 else ''}, got {(lo, hi)}"
                )
        lo, hi = _pair("aspect", self.aspect)
        if not 0 < lo <= hi <= 1:
            raise ValueError(f"trajectories.aspect: need 0 < low <= high <= 1, got {(lo, hi)}")
        if not self.center_offset >= 0:
            raise ValueError(f"trajectories.center_offset must be >= 0, got {self.center_offset}")
        if not self.planes or any(p not in PLANES for p in self.planes):
            raise ValueError(f"trajectories.planes must be a non-empty subset of {PLANES}, got {self.planes}")
        if not 0 < self.reach_margin <= 1:
            raise ValueError(f"trajectories.reach_margin must be in (0, 1], got {self.reach_margin}")
        if not (self.spline_knot_dt > 0 and self.spline_max_step > 0):
            raise ValueError("trajectories.spline_knot_dt and spline_max_step must be > 0")
        if isinstance(self.max_tries, bool) or not isinstance(self.max_tries, int) or self.max_tries < 1:
            raise ValueError(f"trajectories.max_tries must be an integer >= 1, got {self.max_tries!r}")


def _pair(name, value) -> tuple[float, float]:
    if len(value) != 2:
        raise ValueError(f"trajectories.{name} must be a (low, high) pair, got {value!r}")
    return float(value[0]), float(value[1])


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
