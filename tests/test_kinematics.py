"""Damped-least-squares IK of the snake tip: convergence, joint limits, null space, trajectory references."""

import pytest
import torch

from snake_rl.dynamics import SnakeDynamics, SnakeParams
from snake_rl.kinematics import ReferenceTracker, dls_step, joint_references, null_projector, solve_ik
from snake_rl.trajectories import Circle

TARGETS = torch.tensor([[0.3, 0.65, 0.0], [0.0, 0.5, -0.5], [-0.4, 0.2, 0.3], [0.1, 0.9, 0.1]], dtype=torch.float64)


def arm(kinematics="rigid", n=10):
    return SnakeDynamics(SnakeParams(n_links=n, link_length=0.1, link_mass=0.1, kinematics=kinematics))


@pytest.mark.parametrize("kinematics", ["rigid", "paper"])
def test_converges_from_several_starts(kinematics):
    dyn = arm(kinematics)
    g = torch.Generator().manual_seed(0)
    for start in range(3):
        q0 = None if start == 0 else (torch.rand(4, 20, generator=g, dtype=torch.float64) - 0.5)
        res = solve_ik(dyn, TARGETS, q0)
        err = (dyn.tip_position(res.q) - TARGETS).norm(dim=-1)
        assert float(err.max()) < 1e-4, (start, err)
        assert bool(res.converged.all())


def test_joint_limits_are_respected():
    dyn = arm()
    lo, hi = torch.full((20,), -0.35, dtype=torch.float64), torch.full((20,), 0.35, dtype=torch.float64)
    q0 = torch.zeros(4, 20, dtype=torch.float64)
    res = solve_ik(dyn, TARGETS, q0, joint_limits=(lo, hi), max_iters=100)
    assert bool((res.q >= lo - 1e-12).all() and (res.q <= hi + 1e-12).all())
    free = solve_ik(dyn, TARGETS, q0)
    assert float(free.q.abs().max()) > 0.35  # the limits were active somewhere
    # a target reachable inside the limits is still reached
    inside = solve_ik(dyn, TARGETS[:1], q0[:1], joint_limits=(lo, hi))
    assert float(inside.error.max()) < 1e-4
    with pytest.raises(ValueError, match="joint_limits"):
        solve_ik(dyn, TARGETS, q0, joint_limits=(hi, lo))


def test_null_space_pulls_to_rest_without_moving_tip():
    dyn = arm()
    q = solve_ik(dyn, TARGETS).q
    J = dyn.tip_jacobian(q)
    N = null_projector(J)
    assert float((J @ N).abs().max()) < 1e-6
    torch.testing.assert_close(N @ N, N, atol=1e-6, rtol=0)
    q_rest = torch.full_like(q, 0.2)
    q_new = q
    for _ in range(30):
        q_new = dls_step(dyn, q_new, TARGETS, null_gain=0.2, q_rest=q_rest)
    tip_err = (dyn.tip_position(q_new) - TARGETS).norm(dim=-1)
    assert float(tip_err.max()) < 1e-4  # the null-space motion is corrected within each iteration
    # to first order a null-space displacement does not move the tip: halving it quarters the tip motion
    dq = (N @ (q_rest - q).unsqueeze(-1)).squeeze(-1)
    moves = [(dyn.tip_position(q + s * dq) - dyn.tip_position(q)).norm(dim=-1).max() for s in (0.02, 0.01)]
    assert float(moves[1]) < 0.3 * float(moves[0])
    assert bool(((q_new - q_rest).norm(dim=-1) < (q - q_rest).norm(dim=-1) - 0.03).all())

    # ... towards a posture where the pull has no component left in the null space
    def pull(x):
        return (null_projector(dyn.tip_jacobian(x)) @ (q_rest - x).unsqueeze(-1)).norm(dim=(-1, -2))

    assert bool((pull(q_new) < 0.5 * pull(q)).all())


def test_joint_references_follow_the_circle():
    dyn = arm()
    c = Circle(period=10.0)  # fast, so that velocities matter
    dt = 0.01
    t = torch.arange(200, dtype=torch.float64) * dt
    ref = joint_references(dyn, c.positions(t), c.velocities(t), dt)
    assert ref["q_ref"].shape == (200, 20)
    tip = dyn.tip_position(ref["q_ref"])
    assert float((tip - c.positions(t)).norm(dim=-1).max()) < 1e-6
    # J qd_ref reproduces the tip velocity; qd_ref matches finite differences of q_ref
    xd = (dyn.tip_jacobian(ref["q_ref"]) @ ref["qd_ref"].unsqueeze(-1)).squeeze(-1)
    torch.testing.assert_close(xd, c.velocities(t), atol=2e-4, rtol=0)
    qd_fd = (ref["q_ref"][2:] - ref["q_ref"][:-2]) / (2 * dt)
    torch.testing.assert_close(qd_fd, ref["qd_ref"][1:-1], atol=2e-3, rtol=0)
    qdd_fd = (ref["qd_ref"][1:] - ref["qd_ref"][:-1]) / dt
    torch.testing.assert_close(ref["qdd_ref"][1:], qdd_fd)


def test_tracker_requires_reset_and_valid_rate():
    dyn = arm(n=2)
    tr = ReferenceTracker(dyn, 0.01)
    with pytest.raises(RuntimeError, match="reset"):
        tr.update(torch.zeros(1, 3, dtype=torch.float64), torch.zeros(1, 3, dtype=torch.float64))
    with pytest.raises(ValueError, match="null_rate"):
        ReferenceTracker(dyn, 0.01, null_rate=-1.0)
    with pytest.raises(ValueError, match="x_target"):
        solve_ik(dyn, torch.zeros(4, dtype=torch.float64))
