"""SnakeDynamics(algorithm="closed_form"): the opt-in small-batch step against the default paths."""

import math

import pytest
import torch

from snake_rl.dynamics import SnakeDynamics, SnakeParams, numba_arm, numpy_arm
from snake_rl.dynamics.numpy_arm import ROW_LOOP_MAX_BATCH


def _state(B, dtype=torch.float64, seed=0):
    g = torch.Generator().manual_seed(seed)
    u = lambda s: (2 * torch.rand(B, 4, generator=g, dtype=torch.float64) - 1) * s  # noqa: E731
    return u(3.0).to(dtype), u(8.0).to(dtype), u(5.0).to(dtype)


@pytest.mark.parametrize("kinematics", ["rigid", "paper"])
@pytest.mark.parametrize("integrator", ["rk4", "semi_implicit_euler"])
@pytest.mark.parametrize("B", [1, 8, ROW_LOOP_MAX_BATCH + 9])  # row by row, and the NumPy-array path
def test_closed_form_step_matches_default(kinematics, integrator, B):
    params = SnakeParams(armature=[0.1, 0.05, 0.02, 0.1], damping=0.3, link_length=[0.3, 0.25], kinematics=kinematics)
    kw = dict(dtype=torch.float64, integrator=integrator, substeps=4)
    ref, ours = SnakeDynamics(params, **kw), SnakeDynamics(params, algorithm="closed_form", **kw)
    q, qd, tau = _state(B)
    for a, b in zip(ref.step(q, qd, tau, 0.05), ours.step(q, qd, tau, 0.05)):
        assert b.dtype == torch.float64 and b.shape == (B, 4)
        torch.testing.assert_close(b, a, rtol=0, atol=1e-11)
    # per-row models (SnakeDynamics.scaled, as SnakeEnv's model randomization uses)
    ls, ms = 0.8 + 0.4 * torch.rand(B, 2, dtype=torch.float64), 0.5 + torch.rand(B, 1, dtype=torch.float64)
    for a, b in zip(ref.scaled(ls, ms).step(q, qd, tau, 0.05), ours.scaled(ls, ms).step(q, qd, tau, 0.05)):
        torch.testing.assert_close(b, a, rtol=0, atol=1e-11)


def test_closed_form_float32_batch_shapes_and_errors():
    params = SnakeParams(armature=0.1, damping=0.5)
    q, qd, tau = _state(6, torch.float32)
    ref = SnakeDynamics(params, dtype=torch.float64, substeps=4).step(q.double(), qd.double(), tau.double(), 0.05)
    out = SnakeDynamics(params, dtype=torch.float32, substeps=4, algorithm="closed_form").step(q, qd, tau, 0.05)
    assert out[0].dtype == torch.float32
    # computed in float64, rounded once: as close to the float64 result as float32 allows
    for a, b in zip(ref, out):
        torch.testing.assert_close(b.double(), a, rtol=1e-6, atol=1e-6)
    d = SnakeDynamics(params, substeps=2, algorithm="closed_form")
    q1, _ = d.step(q.double().reshape(2, 3, 4), qd.double().reshape(2, 3, 4), torch.zeros(4, dtype=torch.float64), 0.05)
    assert q1.shape == (2, 3, 4)
    bad = q.double().clone()
    bad[2, 1] = math.inf  # one blown-up row turns non-finite, the others are untouched
    q2, qd2 = d.step(bad, qd.double(), tau.double(), 0.05)
    assert not torch.isfinite(q2[2]).all() and torch.isfinite(q2[[0, 1, 3, 4, 5]]).all()
    with pytest.raises(ValueError, match="n_links=2"):
        SnakeDynamics(SnakeParams(n_links=3), algorithm="closed_form")
    with pytest.raises(ValueError, match="algorithm"):
        SnakeDynamics(params, algorithm="closed")


def test_snake_env_with_closed_form_dynamics_matches():
    from snake_rl.envs import SnakeEnv

    envs = [
        SnakeEnv(batch_size=[8], dtype=torch.float64, seed=3, dynamics_algorithm=alg) for alg in ("auto", "closed_form")
    ]
    tds = [e.reset() for e in envs]
    torch.testing.assert_close(tds[0]["observation"], tds[1]["observation"], rtol=0, atol=0)
    g = torch.Generator().manual_seed(0)
    for _ in range(50):
        a = (2 * torch.rand(8, 4, generator=g, dtype=torch.float64) - 1) * 5
        tds = [e.step(td.set("action", a))["next"] for e, td in zip(envs, tds)]
        torch.testing.assert_close(tds[1]["observation"], tds[0]["observation"], rtol=0, atol=1e-10)
        torch.testing.assert_close(tds[1]["reward"], tds[0]["reward"], rtol=1e-12, atol=1e-10)


@pytest.mark.skipif(not numba_arm.AVAILABLE, reason="numba is not installed")
@pytest.mark.parametrize("kinematics", ["rigid", "paper"])
def test_compiled_row_step_is_bit_identical(kinematics):
    """batch_step's rows run numba_arm's compiled step: the same function, so the same bits (training reproduces)."""
    params = SnakeParams(armature=[0.1, 0.05, 0.02, 0.1], damping=0.3, kinematics=kinematics)
    P = numpy_arm.arm_model(params)
    q, qd, tau = (x.tolist() for x in _state(64, seed=3))
    for rk4 in (True, False):
        for row in zip(q, qd, tau):
            args = (*map(tuple, row), P, 0.0125, 4, rk4)
            assert numba_arm.stepper(kinematics)(*args) == numpy_arm.stepper(kinematics)(*args)


def _callee_one(x):
    return x + 1.0


def _callee_two(x):
    return x + 2.0


def h(x):  # the global that _caller calls; compile_with binds it
    raise TypeError("a template")


def _caller(x):
    return h(x) * 2.0


@pytest.mark.skipif(not numba_arm.AVAILABLE, reason="numba is not installed")
def test_the_disk_cache_key_follows_the_callees_code():
    """Numba checks only the caller's source file for its disk cache: the key carries the callees' code digest."""
    one = numba_arm.compile_with(_caller, "cache_key_test_one", h=_callee_one)
    two = numba_arm.compile_with(_caller, "cache_key_test_two", h=_callee_two)
    again = numba_arm.compile_with(_caller, "cache_key_test_three", h=_callee_one)
    assert (one(1.0), two(1.0)) == (4.0, 6.0)
    digest = lambda f: f.py_func.__qualname__.rsplit("_", 1)[1]  # noqa: E731
    assert digest(one) != digest(two)  # another callee: another cache entry
    assert digest(one) == digest(again)  # the same code: the same entry
