"""Task-space trajectories: the paper circle's parameterisation, derivatives, reachability, factory."""

import math

import pytest
import torch

from snake_rl.dynamics import SnakeParams
from snake_rl.trajectories import (
    TRAJECTORIES,
    Circle,
    RandomSpline,
    Waypoints,
    make_trajectory,
    paper_circle,
    plane_axes,
)

ARM10 = SnakeParams(n_links=10, link_length=0.1, link_mass=0.1)
KW = {
    "circle": {},
    "ellipse": {"plane": "xy", "center": (0.2, 0.5, 0.1)},
    "lissajous": {"freqs": (3, 2), "delta": 0.4},
    "figure_eight": {"plane": (1.0, 1.0, 0.0)},
    "helix": {"pitch": 0.05},
    "waypoints": {"points": [[0.5, 0.5, 0.0], [0.0, 0.6, 0.4], [0.3, 0.3, 0.3]]},
    "spline": {"points": [[0.5, 0.5, 0.0], [0.0, 0.6, 0.4], [0.3, 0.3, 0.3], [0.4, 0.2, -0.2]]},
    "random_spline": {"seed": 3},
}


def test_paper_circle_points_and_sense():
    c = paper_circle()
    t = torch.tensor([0.0, 25.0, 50.0, 75.0, 100.0], dtype=torch.float64)
    expected = torch.tensor(
        [[0.3, 0.65, 0.0], [0.0, 0.65, -0.3], [-0.3, 0.65, 0.0], [0.0, 0.65, 0.3], [0.3, 0.65, 0.0]],
        dtype=torch.float64,
    )
    torch.testing.assert_close(c.positions(t), expected, atol=1e-12, rtol=0)
    p = c.positions(torch.linspace(0, 100, 401, dtype=torch.float64))
    assert torch.allclose(p[:, 1], torch.full_like(p[:, 1], 0.65))
    assert torch.allclose(
        (p - torch.tensor([0.0, 0.65, 0.0], dtype=torch.float64)).norm(dim=-1), torch.tensor(0.3, dtype=torch.float64)
    )
    # counterclockwise seen from +y: angular momentum (p - c) x v points along +y
    r = p - torch.tensor([0.0, 0.65, 0.0], dtype=torch.float64)
    L = torch.linalg.cross(r, c.velocities(torch.linspace(0, 100, 401, dtype=torch.float64)))
    assert bool((L[:, 1] > 0).all())
    assert math.isclose(float(p.norm(dim=-1).max()), math.hypot(0.65, 0.3), rel_tol=1e-12)
    c.check_reachable(ARM10)


@pytest.mark.parametrize("name", sorted(TRAJECTORIES))
def test_derivatives_match_finite_differences(name):
    tr = make_trajectory(name, **KW[name])
    t = torch.linspace(0.37, 0.98 * tr.horizon, 41, dtype=torch.float64)
    h = 1e-5
    v_fd = (tr.positions(t + h) - tr.positions(t - h)) / (2 * h)
    a_fd = (tr.velocities(t + h) - tr.velocities(t - h)) / (2 * h)
    assert tr.positions(t).shape == (41, 3)
    torch.testing.assert_close(tr.velocities(t), v_fd, atol=1e-7, rtol=1e-6)
    torch.testing.assert_close(tr.accelerations(t), a_fd, atol=1e-6, rtol=1e-5)


@pytest.mark.parametrize("plane", ["xz", "xy", "yz", (0.3, -1.0, 2.0)])
def test_plane_axes_orthonormal_and_counterclockwise(plane):
    n, u, v = plane_axes(plane)
    M = torch.stack([u, v, n])
    torch.testing.assert_close(M @ M.T, torch.eye(3, dtype=torch.float64), atol=1e-12, rtol=0)
    assert float(torch.det(M)) == pytest.approx(1.0)
    c = Circle(center=(0.0, 0.5, 0.0), radius=0.2, plane=plane, period=10.0)
    t = torch.linspace(0, 10, 50, dtype=torch.float64)
    L = torch.linalg.cross(c.positions(t) - c.center, c.velocities(t))
    assert bool((L @ n > 0).all())
    assert torch.allclose((c.positions(t) - c.center) @ n, torch.zeros(50, dtype=torch.float64), atol=1e-12)


def test_batched_parameters_broadcast_over_rows():
    c = Circle(
        radius=torch.tensor([0.2, 0.3]),
        center=torch.tensor([[0.0, 0.6, 0.0], [0.0, 0.7, 0.0]]),
        period=torch.tensor([10.0, 100.0]),
    )
    t = torch.rand(2, 7, dtype=torch.float64) * 10
    p = c.positions(t)
    assert p.shape == (2, 7, 3)
    for b, (r, y, T) in enumerate([(0.2, 0.6, 10.0), (0.3, 0.7, 100.0)]):
        ref = Circle(radius=r, center=(0.0, y, 0.0), period=T).positions(t[b])
        torch.testing.assert_close(p[b], ref, atol=1e-6, rtol=0)


def test_waypoints_pass_through_points_on_straight_lines():
    pts = torch.tensor([[0.5, 0.5, 0.0], [0.0, 0.6, 0.4], [0.3, 0.3, 0.3]], dtype=torch.float64)
    w = Waypoints(pts, segment_time=4.0)
    torch.testing.assert_close(
        w.positions(torch.tensor([0.0, 4.0, 8.0, 12.0], dtype=torch.float64)),
        torch.cat([pts, pts[-1:]]),
        atol=1e-12,
        rtol=0,
    )
    torch.testing.assert_close(
        w.velocities(torch.tensor([0.0, 4.0, 8.0], dtype=torch.float64)),
        torch.zeros(3, 3, dtype=torch.float64),
        atol=1e-12,
        rtol=0,
    )
    mid = w.positions(torch.linspace(0.1, 3.9, 20, dtype=torch.float64))  # on segment 0
    d = pts[1] - pts[0]
    off = torch.linalg.cross(mid - pts[0], d.expand_as(mid))
    assert float(off.norm(dim=-1).max()) < 1e-12
    with pytest.raises(ValueError, match="times"):
        Waypoints(pts, times=[0.0, 2.0, 1.0])


def test_random_spline_seeded_and_inside_workspace():
    a, b, c = RandomSpline(seed=1), RandomSpline(seed=1), RandomSpline(seed=2)
    t = torch.linspace(0, 100, 300, dtype=torch.float64)
    torch.testing.assert_close(a.positions(t), b.positions(t))
    assert float((a.positions(t) - c.positions(t)).abs().max()) > 1e-2
    for seed in range(5):
        RandomSpline(seed=seed).check_reachable(ARM10, floor=0.0)
    steps = a.points[1:] - a.points[:-1]
    assert float(steps.norm(dim=-1).max()) <= 0.25 + 1e-12


def test_check_reachable_rejects_far_and_low_points():
    with pytest.raises(ValueError, match="not reachable"):
        Circle(center=(0.0, 0.9, 0.0), radius=0.5).check_reachable(ARM10)
    with pytest.raises(ValueError, match="floor"):
        Circle(center=(0.0, 0.1, 0.0), radius=0.3, plane="xy").check_reachable(1.0, floor=0.0)
    Circle(center=(0.0, 0.1, 0.0), radius=0.3, plane="xy").check_reachable(1.0)  # no floor: fine
    with pytest.raises(ValueError, match="margin"):
        Circle().check_reachable(1.0, margin=1.5)


def test_bad_arguments_name_the_field():
    with pytest.raises(ValueError, match="trajectory name"):
        make_trajectory("square")
    with pytest.raises(ValueError, match="radius"):
        Circle(radius=-0.1)
    with pytest.raises(ValueError, match="period"):
        Circle(period=0.0)
    with pytest.raises(ValueError, match="plane"):
        Circle(plane="xw")
    with pytest.raises(ValueError, match="freqs"):
        make_trajectory("lissajous", freqs=(1.5, 2))
    with pytest.raises(ValueError, match="r_min"):
        RandomSpline(r_min=0.9, r_max=0.5)
