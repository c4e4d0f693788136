"""Knot-based trajectories: straight segments between waypoints, Catmull-Rom and random splines."""

from __future__ import annotations

import math
from typing import Optional, Sequence

import torch

from snake_rl.trajectories.base import MAX_REDRAWS, Trajectory, _positive, _vec3


class _Piecewise(Trajectory):
    """Shared time handling of knot-based trajectories: knot times ``times`` (K,), increasing."""

    def _locate(self, t: torch.Tensor):
        t = torch.as_tensor(t)
        if not t.is_floating_point():
            t = t.to(torch.float64)
        knots = self.times.to(dtype=t.dtype, device=t.device)
        tc = t.clamp(float(knots[0]), float(knots[-1]))
        idx = (torch.searchsorted(knots, tc.contiguous(), right=True) - 1).clamp(0, len(knots) - 2)
        h = knots[idx + 1] - knots[idx]
        s = (tc - knots[idx]) / h
        inside = ((t >= knots[0]) & (t <= knots[-1])).to(t.dtype)  # derivatives vanish outside
        return t, idx, s, h, inside

    # subclasses define _eval(t, k): the k-th time derivative (k in {0, 1, 2})
    def positions(self, t):
        return self._eval(t, 0)

    def velocities(self, t):
        return self._eval(t, 1)

    def accelerations(self, t):
        return self._eval(t, 2)


class Waypoints(_Piecewise):
    """Straight segments between waypoints, each traversed with a smooth (quintic) time scaling.

    Between waypoints P_k and P_{k+1}: p = P_k + sigma(s) (P_{k+1} - P_k), s = (t - t_k) / (t_{k+1} - t_k),
    sigma(s) = 10 s^3 - 15 s^4 + 6 s^5, so velocity and acceleration are zero at every waypoint and
    the path is exactly the polyline. Before the first / after the last time the tip rests.

    Args:
        points: (K, 3) waypoints, K >= 2.
        segment_time: seconds per segment (> 0), or ``times`` (K,) increasing knot times starting at 0.
        loop: append the first waypoint at the end (closed polygon).
    """

    def __init__(
        self, points, segment_time: float = 10.0, times: Optional[Sequence[float]] = None, loop: bool = False
    ) -> None:
        pts = _vec3("points", points)
        if pts.dim() != 2 or pts.shape[0] < 2:
            raise ValueError(f"points must have shape (K, 3) with K >= 2, got {tuple(pts.shape)}")
        if loop:
            pts = torch.cat([pts, pts[:1]], 0)
        self.points = pts
        if times is None:
            _positive("segment_time", segment_time)
            self.times = torch.arange(pts.shape[0], dtype=torch.float64) * float(segment_time)
        else:
            tt = torch.as_tensor(times, dtype=torch.float64)
            if tt.shape != (pts.shape[0],) or bool((tt[1:] <= tt[:-1]).any()):
                raise ValueError(f"times must be {pts.shape[0]} strictly increasing values, got {times!r}")
            self.times = tt
        self.horizon = float(self.times[-1])

    def _eval(self, t, k):
        t, idx, s, h, inside = self._locate(t)
        kw = dict(dtype=t.dtype, device=t.device)
        P = self.points.to(**kw)
        d = P[idx + 1] - P[idx]
        if k == 0:
            sig = s**3 * (10 - 15 * s + 6 * s * s)
            return P[idx] + sig.unsqueeze(-1) * d
        if k == 1:
            sig = 30 * s * s * (1 - s) ** 2 / h
        else:
            sig = 60 * s * (1 - s) * (1 - 2 * s) / (h * h)
        return (sig * inside).unsqueeze(-1) * d


class CatmullRom(_Piecewise):
    """C1 cubic (uniform Catmull-Rom) spline through control points ``points`` (K, 3) at knot times.

    Tangent at knot k: (P_{k+1} - P_{k-1}) / (t_{k+1} - t_{k-1}); zero at the two ends, so the
    trajectory starts and ends at rest.
    """

    def __init__(self, points, knot_dt: float = 10.0) -> None:
        pts = _vec3("points", points)
        if pts.dim() != 2 or pts.shape[0] < 2:
            raise ValueError(f"points must have shape (K, 3) with K >= 2, got {tuple(pts.shape)}")
        _positive("knot_dt", knot_dt)
        self.points = pts
        self.times = torch.arange(pts.shape[0], dtype=torch.float64) * float(knot_dt)
        tang = torch.zeros_like(pts)
        tang[1:-1] = (pts[2:] - pts[:-2]) / (2.0 * knot_dt)
        self.tangents = tang
        self.horizon = float(self.times[-1])

    def _eval(self, t, k):
        t, idx, s, h, inside = self._locate(t)
        kw = dict(dtype=t.dtype, device=t.device)
        P, M = self.points.to(**kw), self.tangents.to(**kw)
        p0, p1, m0, m1 = P[idx], P[idx + 1], M[idx] * h.unsqueeze(-1), M[idx + 1] * h.unsqueeze(-1)
        if k == 0:
            b = (2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2)
            scale = torch.ones_like(s)
        elif k == 1:
            b = (6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s)
            scale = inside / h
        else:
            b = (12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2)
            scale = inside / (h * h)
        out = sum(bi.unsqueeze(-1) * x for bi, x in zip(b, (p0, m0, p1, m1)))
        return out * scale.unsqueeze(-1)


class RandomSpline(CatmullRom):
    """A seeded random smooth trajectory: a :class:`CatmullRom` spline through random points in a shell.

    Control points are drawn uniformly in spherical coordinates around the base: distance in
    [r_min, r_max] (fractions of ``reach``), elevation above the horizontal plane in
    [elevation_min, elevation_max] (radians), azimuth in [0, 2 pi); consecutive points are at most
    ``max_step`` metres apart (a draw farther away is pulled towards its predecessor and redrawn if
    that leaves the band). The first point is ``start`` if given.

    Args:
        duration: seconds (> 0); the spline has ceil(duration / knot_dt) + 1 knots.
        knot_dt: seconds between control points (> 0).
        reach: arm reach in metres (1.0 for the 10 x 0.1 m arm).
        r_min, r_max: distance band as fractions of reach, 0 <= r_min < r_max <= 0.95 by default margin.
        elevation_min, elevation_max: radians, in [-pi/2, pi/2].
        max_step: metres between consecutive control points (> 0).
        seed: integer seed of the generator (same seed, same trajectory).
        start: optional (3,) first point.
    """

    def __init__(
        self,
        duration: float = 100.0,
        knot_dt: float = 10.0,
        reach: float = 1.0,
        r_min: float = 0.45,
        r_max: float = 0.85,
        elevation_min: float = 0.3,
        elevation_max: float = 1.3,
        max_step: float = 0.25,
        seed: int = 0,
        start=None,
    ) -> None:
        _positive("duration", duration)
        _positive("knot_dt", knot_dt)
        _positive("reach", reach)
        _positive("max_step", max_step)
        if not (0.0 <= r_min < r_max <= 1.0):
            raise ValueError(f"need 0 <= r_min < r_max <= 1 (fractions of reach), got r_min={r_min}, r_max={r_max}")
        if not (-math.pi / 2 <= elevation_min <= elevation_max <= math.pi / 2):
            raise ValueError(
                f"need -pi/2 <= elevation_min <= elevation_max <= pi/2, got {elevation_min}, {elevation_max}"
            )
        g = torch.Generator().manual_seed(int(seed))
        k = int(math.ceil(duration / knot_dt)) + 1

        def draw() -> torch.Tensor:
            r, el, az = (
                lo + (hi - lo) * float(torch.rand(1, generator=g, dtype=torch.float64))
                for lo, hi in ((r_min * reach, r_max * reach), (elevation_min, elevation_max), (0.0, 2 * math.pi))
            )
            return torch.tensor(
                [r * math.cos(el) * math.cos(az), r * math.sin(el), -r * math.cos(el) * math.sin(az)],
                dtype=torch.float64,
            )

        def inside(p: torch.Tensor) -> bool:
            r = float(p.norm())
            el = math.asin(max(-1.0, min(1.0, float(p[1]) / max(r, 1e-12))))
            tol = 1e-9
            return r_min * reach - tol <= r <= r_max * reach + tol and elevation_min - tol <= el <= elevation_max + tol

        pts = [draw() if start is None else _vec3("start", start).clone()]
        for _ in range(1, k):  # each next point: a draw pulled to within max_step, redrawn until it is in the band
            nxt = pts[-1]
            for _ in range(MAX_REDRAWS):
                cand = draw()
                d = cand - pts[-1]
                if float(d.norm()) > max_step:
                    cand = pts[-1] + d * (max_step / float(d.norm()))
                if inside(cand):
                    nxt = cand
                    break
            pts.append(nxt)
        pts = torch.stack(pts)
        super().__init__(pts, knot_dt)
        self.seed = int(seed)
