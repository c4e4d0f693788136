"""``SnakeDynamics(algorithm="compiled")``: the Numba articulated-body RK4 against the torch one."""

from __future__ import annotations

import pytest
import torch

from snake_rl.controllers.compiled import AVAILABLE
from snake_rl.dynamics import SnakeDynamics, SnakeParams
from snake_rl.envs import SnakeEnv

pytestmark = [
    pytest.mark.skipif(not AVAILABLE, reason="the compiled step needs numba"),
    pytest.mark.usefixtures("one_torch_thread"),
]
ARM = SnakeParams(n_links=10, link_length=0.1, link_mass=0.1, damping=0.02)


def _state(B, dtype=torch.float64, seed=0):
    g = torch.Generator().manual_seed(seed)
    return tuple((torch.rand(B, ARM.n_dof, generator=g, dtype=torch.float64) - 0.5).to(dtype) for _ in range(3))


@pytest.mark.parametrize("integrator,substeps", [("rk4", 1), ("rk4", 3), ("semi_implicit_euler", 2)])
def test_the_compiled_step_is_the_torch_step(integrator, substeps):
    """Per-row lengths and masses (``scaled``) included; the same float64 RK4 to round-off."""
    q, qd, tau = _state(16)
    scale = 0.8 + 0.4 * torch.rand(16, 1, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    ref = SnakeDynamics(ARM, algorithm="aba", integrator=integrator, substeps=substeps).scaled(scale, 1 / scale)
    fast = SnakeDynamics(ARM, algorithm="compiled", integrator=integrator, substeps=substeps).scaled(scale, 1 / scale)
    for _ in range(20):
        (q1, qd1), (q2, qd2) = ref.step(q, qd, tau, 0.005), fast.step(q, qd, tau, 0.005)
        assert float((q1 - q2).abs().max()) < 1e-12 and float((qd1 - qd2).abs().max()) < 1e-10
        q, qd = q1, qd1


def test_threads_change_no_bit_and_float32_is_cast_back():
    q, qd, tau = _state(64, torch.float32)
    dyn = SnakeDynamics(ARM, algorithm="compiled", dtype=torch.float32)
    one = dyn.step(q, qd, tau, 0.005)
    n = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        two = dyn.step(q, qd, tau, 0.005)
    finally:
        torch.set_num_threads(n)
    assert one[0].dtype == torch.float32 and torch.equal(one[0], two[0]) and torch.equal(one[1], two[1])


def test_snake_env_with_compiled_dynamics_matches():
    envs = [SnakeEnv(n_links=10, batch_size=[8], seed=3, dynamics_algorithm=a) for a in ("aba", "compiled")]
    tds = [e.reset() for e in envs]
    torch.testing.assert_close(tds[0]["observation"], tds[1]["observation"], rtol=0, atol=0)
    g = torch.Generator().manual_seed(0)
    for _ in range(20):
        a = (2 * torch.rand(8, ARM.n_dof, generator=g) - 1) * 5
        tds = [e.step(td.set("action", a))["next"] for e, td in zip(envs, tds)]
        # a float32 env: the compiled step runs in float64 and is cast back
        torch.testing.assert_close(tds[1]["observation"], tds[0]["observation"], rtol=1e-4, atol=1e-5)


def test_the_paper_kinematics_is_refused():
    with pytest.raises(ValueError, match='algorithm="compiled" needs kinematics="rigid"'):
        SnakeDynamics(SnakeParams(n_links=3, kinematics="paper"), algorithm="compiled")
