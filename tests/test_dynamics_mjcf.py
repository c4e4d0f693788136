"""The MuJoCo model of the benchmark describes the same system as SnakeDynamics (a fair peer)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from snake_rl.dynamics import SnakeDynamics, SnakeParams
from snake_rl.dynamics.mjcf import mujoco_model, snake_mjcf

mujoco = pytest.importorskip("mujoco")


def _params(n, seed=0):
    rng = np.random.default_rng(seed)
    return SnakeParams(
        n_links=n,
        link_length=list(rng.uniform(0.05, 0.4, n)),
        link_mass=list(rng.uniform(0.05, 1.0, n)),
        armature=list(rng.uniform(5e-4, 5e-3, 2 * n)),
        damping=list(rng.uniform(0.0, 0.05, 2 * n)),
    )


@pytest.mark.parametrize("n", [1, 2, 3, 10])
def test_mujoco_qacc_matches_forward_dynamics(n):
    params = _params(n)
    model = mujoco_model(params, dt=0.005)
    data = mujoco.MjData(model)
    dyn = SnakeDynamics(params)
    rng = np.random.default_rng(n)
    for _ in range(3):
        q, qd, tau = rng.uniform(-3, 3, 2 * n), rng.uniform(-2, 2, 2 * n), rng.uniform(-1, 1, 2 * n)
        data.qpos[:], data.qvel[:], data.ctrl[:] = q, qd, tau
        mujoco.mj_forward(model, data)
        ours = dyn.forward_dynamics(*(torch.as_tensor(x) for x in (q, qd, tau))).numpy()
        # MuJoCo needs a (tiny, 1e-10 m a^2) rotational inertia per point mass: agreement ~1e-8
        np.testing.assert_allclose(data.qacc, ours, rtol=0, atol=1e-7 * np.abs(ours).max())
        joints = dyn.forward_kinematics(torch.as_tensor(q)).numpy()
        np.testing.assert_allclose(data.xpos[1:], joints[:-1], atol=1e-12)


def test_mujoco_rk4_step_matches_ours():
    params, dt = _params(3, seed=4), 0.005
    model = mujoco_model(params, dt=dt, integrator="RK4")
    data = mujoco.MjData(model)
    rng = np.random.default_rng(9)
    q, qd, tau = rng.uniform(-3, 3, 6), rng.uniform(-2, 2, 6), rng.uniform(-1, 1, 6)
    data.qpos[:], data.qvel[:], data.ctrl[:] = q, qd, tau
    for _ in range(10):
        mujoco.mj_step(model, data)
    dyn = SnakeDynamics(params, integrator="rk4")
    qt, qdt, taut = (torch.as_tensor(x) for x in (q, qd, tau))
    for _ in range(10):
        qt, qdt = dyn.step(qt, qdt, taut, dt)
    np.testing.assert_allclose(data.qpos, qt.numpy(), atol=1e-8)
    np.testing.assert_allclose(data.qvel, qdt.numpy(), atol=1e-6 * np.abs(data.qvel).max())


def test_mjcf_rejects_what_it_cannot_model():
    with pytest.raises(ValueError, match="kinematics"):
        snake_mjcf(SnakeParams(kinematics="paper"))
    with pytest.raises(ValueError, match="dt"):
        snake_mjcf(SnakeParams(), dt=0.0)
    with pytest.raises(ValueError, match="integrator"):
        snake_mjcf(SnakeParams(), integrator="rk5")
    with pytest.raises(ValueError, match="inertia_fraction"):
        snake_mjcf(SnakeParams(), inertia_fraction=0.0)
