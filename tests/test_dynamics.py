"""SnakeDynamics against independent references: Pinocchio (rigid) and autograd Euler-Lagrange (paper)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from dynamics_refs import PaperLagrangian, PinRef

from snake_rl.dynamics import SnakeDynamics, SnakeParams

pytest.importorskip("pinocchio")

N_LINKS = [1, 2, 3, 10, 20]
RTOL = 1e-9


def _params(n, kinematics="rigid", damping=0.0, seed=0):
    rng = np.random.default_rng(seed)
    return SnakeParams(
        n_links=n,
        link_length=list(rng.uniform(0.05, 0.4, n)),
        link_mass=list(rng.uniform(0.05, 1.0, n)),
        gravity=9.81,
        armature=list(rng.uniform(5e-4, 5e-3, 2 * n)),
        damping=damping,
        kinematics=kinematics,
    )


def _states(n, count=4, seed=1):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (count, 2 * n))
    qd = rng.uniform(-3.0, 3.0, (count, 2 * n))
    tau = rng.uniform(-1.0, 1.0, (count, 2 * n))
    return q, qd, tau


def _close(actual, expected, rtol=RTOL):
    actual, expected = np.asarray(actual), np.asarray(expected)
    scale = max(np.abs(expected).max(), 1e-12)
    np.testing.assert_allclose(actual, expected, rtol=0, atol=rtol * scale)


# ---------------------------------------------------------------------------------------- rigid vs Pinocchio
@pytest.mark.parametrize("algorithm", ["aba", "cholesky"])
@pytest.mark.parametrize("n", N_LINKS)
def test_rigid_matches_pinocchio(n, algorithm):
    params = _params(n, damping=0.02)
    ref = PinRef(params)
    dyn = SnakeDynamics(params, dtype=torch.float64, algorithm=algorithm)
    q, qd, tau = _states(n)
    t = lambda x: torch.as_tensor(x, dtype=torch.float64)  # noqa: E731
    H = dyn.mass_matrix(t(q)).numpy()
    bias = dyn.bias(t(q), t(qd)).numpy()
    G = dyn.gravity(t(q)).numpy()
    qdd = dyn.forward_dynamics(t(q), t(qd), t(tau)).numpy()
    joints = dyn.forward_kinematics(t(q)).numpy()
    tip_jac = dyn.tip_jacobian(t(q)).numpy()
    for k in range(len(q)):
        _close(H[k], ref.mass_matrix(q[k]))
        _close(bias[k], ref.bias(q[k], qd[k]))
        _close(G[k], ref.gravity(q[k]))
        _close(qdd[k], ref.forward_dynamics(q[k], qd[k], tau[k]), rtol=1e-8)
        _close(joints[k], ref.joints_and_tip(q[k]))
        _close(tip_jac[k], ref.tip_jacobian(q[k]))


def test_rigid_inverse_dynamics_matches_pinocchio_rnea():
    import pinocchio as pin

    params = _params(3, damping=0.05)
    ref = PinRef(params)
    dyn = SnakeDynamics(params)
    q, qd, qdd = _states(3, seed=7)
    tau = dyn.inverse_dynamics(torch.as_tensor(q), torch.as_tensor(qd), torch.as_tensor(qdd)).numpy()
    for k in range(len(q)):
        expected = pin.rnea(ref.model, ref.data, q[k], qd[k], qdd[k]) + np.array(params.dampings) * qd[k]
        _close(tau[k], expected)


# ---------------------------------------------------------------------------------------- paper vs autograd
@pytest.mark.parametrize("n", [1, 2, 3])
def test_paper_matches_autograd_lagrangian(n):
    params = _params(n, kinematics="paper", damping=0.03)
    ref = PaperLagrangian(params)
    dyn = SnakeDynamics(params, dtype=torch.float64)
    q, qd, tau = (torch.as_tensor(x) for x in _states(n, count=3))
    H, bias, G = dyn.mass_matrix(q), dyn.bias(q, qd), dyn.gravity(q)
    qdd, energy = dyn.forward_dynamics(q, qd, tau), dyn.energy(q, qd)
    for k in range(len(q)):
        _close(H[k], ref.mass_matrix(q[k]))
        _close(bias[k], ref.bias(q[k], qd[k]))
        _close(G[k], ref.gravity(q[k]))
        _close(qdd[k], ref.forward_dynamics(q[k], qd[k], tau[k]), rtol=1e-8)
        _close(energy[k], ref.energy(q[k], qd[k]))
    # Eq. (10)-(11) tip: p_{N+1} = sum a_i d_i
    A, B = torch.cumsum(q[:, 0::2], -1), torch.cumsum(q[:, 1::2], -1)
    d = torch.stack([torch.cos(A) * torch.cos(B), torch.sin(B), -torch.sin(A) * torch.cos(B)], -1)
    tip = (torch.tensor(params.lengths, dtype=torch.float64)[:, None] * d).sum(-2)
    _close(dyn.tip_position(q), tip)


def test_rigid_and_paper_agree_in_the_plane():
    """With all yaw angles and rates zero both kinematic models describe the same planar arm."""
    q, qd, tau = (torch.as_tensor(x) for x in _states(3, seed=3))
    q[:, 0::2] = 0.0
    qd[:, 0::2] = 0.0
    rigid, paper = (SnakeDynamics(_params(3, kinematics=k)) for k in ("rigid", "paper"))
    _close(rigid.forward_kinematics(q), paper.forward_kinematics(q))
    # the pitch motion is the same planar arm; the yaw axes (and so the yaw rows) differ
    _close(rigid.forward_dynamics(q, qd, tau)[:, 1::2], paper.forward_dynamics(q, qd, tau)[:, 1::2], rtol=1e-8)
    _close(rigid.energy(q, qd), paper.energy(q, qd))


# ---------------------------------------------------------------------------------------- structure
@pytest.mark.parametrize("kinematics", ["rigid", "paper"])
def test_mass_matrix_symmetric_positive_definite(kinematics):
    dyn = SnakeDynamics(_params(10, kinematics=kinematics))
    q = torch.as_tensor(_states(10, count=8)[0])
    H = dyn.mass_matrix(q)
    torch.testing.assert_close(H, H.transpose(-1, -2), rtol=0, atol=1e-14)
    assert torch.linalg.eigvalsh(H).min() > 0


@pytest.mark.parametrize("kinematics", ["rigid", "paper"])
def test_inverse_of_forward_dynamics(kinematics):
    dyn = SnakeDynamics(_params(10, kinematics=kinematics, damping=0.1))
    q, qd, tau = (torch.as_tensor(x) for x in _states(10))
    qdd = dyn.forward_dynamics(q, qd, tau)
    _close(dyn.inverse_dynamics(q, qd, qdd), tau, rtol=1e-8)


@pytest.mark.parametrize("kinematics", ["rigid", "paper"])
def test_energy_conserved_without_damping_and_decays_with_it(kinematics):
    q0, qd0, _ = (torch.as_tensor(x) for x in _states(3, count=2, seed=5))
    dyn = SnakeDynamics(_params(3, kinematics=kinematics), integrator="rk4")
    e0 = dyn.energy(q0, qd0)
    q, qd, zero = q0, qd0, torch.zeros_like(q0)
    for _ in range(100):
        q, qd = dyn.step(q, qd, zero, 2e-3)
    drift = (dyn.energy(q, qd) - e0).abs() / e0.abs().clamp_min(1.0)
    assert drift.max() < 1e-6, drift
    assert (q - q0).abs().max() > 0.1  # it really moved

    damped = SnakeDynamics(_params(3, kinematics=kinematics, damping=0.05), integrator="rk4")
    q, qd, prev = q0, qd0, damped.energy(q0, qd0)
    for _ in range(50):
        q, qd = damped.step(q, qd, zero, 2e-3)
        e = damped.energy(q, qd)
        assert (e <= prev + 1e-12).all()
        prev = e
    assert (prev < e0 - 1e-3).all()


@pytest.mark.parametrize("kinematics", ["rigid", "paper"])
def test_float32_close_to_float64(kinematics):
    params = _params(10, kinematics=kinematics)
    q, qd, tau = (torch.as_tensor(x) for x in _states(10))
    d64, d32 = SnakeDynamics(params, dtype=torch.float64), SnakeDynamics(params, dtype=torch.float32)
    f = lambda x: x.float()  # noqa: E731
    qdd64 = d64.forward_dynamics(q, qd, tau)
    qdd32 = d32.forward_dynamics(f(q), f(qd), f(tau))
    assert qdd32.dtype == torch.float32
    assert ((qdd32.double() - qdd64).abs().max() / qdd64.abs().max()) < 1e-3
    s64 = d64.step(q, qd, tau, 5e-3)
    s32 = d32.step(f(q), f(qd), f(tau), 5e-3)
    for a, b in zip(s32, s64):
        assert a.dtype == torch.float32
        assert ((a.double() - b).abs().max() / b.abs().max()) < 1e-4


@pytest.mark.parametrize("kinematics", ["rigid", "paper"])
@pytest.mark.parametrize("batch", [(), (1,), (4, 3)])
def test_batch_shapes(kinematics, batch):
    n = 3
    dyn = SnakeDynamics(_params(n, kinematics=kinematics))
    g = torch.Generator().manual_seed(0)
    q, qd, tau = (torch.randn(*batch, 2 * n, generator=g, dtype=torch.float64) for _ in range(3))
    flat = [x.reshape(-1, 2 * n) for x in (q, qd, tau)]
    assert dyn.forward_kinematics(q).shape == (*batch, n + 1, 3)
    assert dyn.mass_matrix(q).shape == (*batch, 2 * n, 2 * n)
    assert dyn.energy(q, qd).shape == batch
    assert dyn.tip_jacobian(q).shape == (*batch, 3, 2 * n)
    for name, args in [("bias", 2), ("forward_dynamics", 3), ("inverse_dynamics", 3)]:
        out = getattr(dyn, name)(*(q, qd, tau)[:args])
        assert out.shape == (*batch, 2 * n)
        _close(out.reshape(-1, 2 * n), getattr(dyn, name)(*flat[:args]))
    q1, qd1 = dyn.step(q, qd, tau, 0.01)
    assert q1.shape == qd1.shape == (*batch, 2 * n)
    q2, qd2 = dyn.step(*flat, 0.01)
    _close(q1.reshape(-1, 2 * n), q2)
    _close(qd1.reshape(-1, 2 * n), qd2)


def test_scaled_per_env_factors_match_separate_models():
    params = _params(3)
    dyn = SnakeDynamics(params)
    q, qd, tau = (torch.as_tensor(x) for x in _states(3, count=2))
    ls = torch.tensor([[0.8, 1.0, 1.2], [1.1, 0.9, 1.0]], dtype=torch.float64)
    ms = torch.tensor([[1.5], [0.7]], dtype=torch.float64)
    scaled = dyn.scaled(ls, ms)
    qdd = scaled.forward_dynamics(q, qd, tau)
    tips = scaled.tip_position(q)
    q1, _ = scaled.step(q, qd, tau, 0.01)
    for k in range(2):
        pk = SnakeParams(
            n_links=3,
            link_length=[a * s for a, s in zip(params.lengths, ls[k].tolist())],
            link_mass=[m * float(ms[k, 0]) for m in params.masses],
            armature=list(params.armatures),
        )
        ref = PinRef(pk)
        _close(qdd[k], ref.forward_dynamics(q[k].numpy(), qd[k].numpy(), tau[k].numpy()), rtol=1e-8)
        _close(tips[k], ref.joints_and_tip(q[k].numpy())[-1])
        single = SnakeDynamics(pk)
        _close(q1[k], single.step(q[k], qd[k], tau[k], 0.01)[0])


# ---------------------------------------------------------------------------------------- integrators
def _integrate(dyn, q, qd, tau, dt, t_end):
    for _ in range(round(t_end / dt)):
        q, qd = dyn.step(q, qd, tau, dt)
    return torch.cat([q, qd], -1)


@pytest.mark.parametrize("integrator,order", [("rk4", 4), ("semi_implicit_euler", 1)])
def test_integrators_converge_at_their_order(integrator, order):
    params = _params(2)
    q, qd, tau = (torch.as_tensor(x) for x in _states(2, count=2, seed=11))
    qd = 0.3 * qd
    t_end = 0.08
    fine = _integrate(SnakeDynamics(params, integrator="rk4"), q, qd, tau, 5e-4, t_end)
    dyn = SnakeDynamics(params, integrator=integrator)
    dts = [0.02, 0.01, 0.005] if integrator == "rk4" else [0.004, 0.002, 0.001]
    errors = [(_integrate(dyn, q, qd, tau, dt, t_end) - fine).abs().max().item() for dt in dts]
    rates = [np.log2(errors[i] / errors[i + 1]) for i in range(len(errors) - 1)]
    assert errors[-1] < errors[0]
    assert min(rates) > order - 0.5, (errors, rates)


@pytest.mark.parametrize("integrator", ["rk4", "semi_implicit_euler"])
def test_substeps_equal_repeated_small_steps(integrator):
    params = _params(3)
    q, qd, tau = (torch.as_tensor(x) for x in _states(3, count=2))
    sub = SnakeDynamics(params, integrator=integrator, substeps=4)
    one = SnakeDynamics(params, integrator=integrator, substeps=1)
    expected = _integrate(one, q, qd, tau, 0.0025, 0.01)
    _close(torch.cat(sub.step(q, qd, tau, 0.01), -1), expected, rtol=1e-12)
    assert (torch.cat(one.step(q, qd, tau, 0.01), -1) - expected).abs().max() > 1e-9  # substeps change things


# ---------------------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "kwargs,field",
    [
        (dict(n_links=0), "n_links"),
        (dict(n_links=-2), "n_links"),
        (dict(n_links=2.5), "n_links"),
        (dict(n_links=True), "n_links"),
        (dict(link_length=0.0), "link_length"),
        (dict(link_length=-0.1), "link_length"),
        (dict(link_length=float("nan")), "link_length"),
        (dict(n_links=3, link_length=[0.1, 0.2]), "link_length"),
        (dict(link_length="abc"), "link_length"),
        (dict(n_links=3, link_length="123"), "link_length"),
        (dict(link_mass=0.0), "link_mass"),
        (dict(link_mass=-1.0), "link_mass"),
        (dict(n_links=2, link_mass=[0.1, 0.1, 0.1]), "link_mass"),
        (dict(gravity=-9.81), "gravity"),
        (dict(gravity=float("inf")), "gravity"),
        (dict(armature=-1e-3), "armature"),
        (dict(n_links=2, armature=[1e-3] * 3), "armature"),
        (dict(damping=-0.1), "damping"),
        (dict(kinematics="dh"), "kinematics"),
    ],
)
def test_invalid_params_raise_value_error_naming_field(kwargs, field):
    with pytest.raises(ValueError, match=field) as info:
        SnakeParams(**kwargs)
    assert any(word in str(info.value) for word in (">", "one of", "values", "floats")), info.value


@pytest.mark.parametrize(
    "kwargs,field",
    [(dict(integrator="euler"), "integrator"), (dict(substeps=0), "substeps"), (dict(substeps=1.5), "substeps")],
)
def test_invalid_dynamics_options_raise(kwargs, field):
    with pytest.raises(ValueError, match=field):
        SnakeDynamics(SnakeParams(), **kwargs)


@pytest.mark.parametrize("dt", [0.0, -0.01, float("nan"), float("inf")])
def test_invalid_dt_raises(dt):
    dyn = SnakeDynamics(SnakeParams())
    z = torch.zeros(4, dtype=torch.float64)
    with pytest.raises(ValueError, match="dt"):
        dyn.step(z, z, z, dt)


def test_auto_algorithm_switches_by_batch_and_both_paths_agree():
    params = _params(3, damping=0.02)
    auto = SnakeDynamics(params, aba_min_batch=8)
    assert not auto._use_aba(torch.Size([7])) and auto._use_aba(torch.Size([2, 4]))
    assert not SnakeDynamics(_params(3, kinematics="paper"), aba_min_batch=0)._use_aba(torch.Size([64]))
    aba, chol = (SnakeDynamics(params, algorithm=a) for a in ("aba", "cholesky"))
    q, qd, tau = (torch.as_tensor(x) for x in _states(3, count=16))
    for a, b in zip(aba.step(q, qd, tau, 0.01), chol.step(q, qd, tau, 0.01)):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-10)
    for a, b in zip(auto.step(q, qd, tau, 0.01), aba.step(q, qd, tau, 0.01)):  # 16 >= 8: ABA
        torch.testing.assert_close(a, b, rtol=0, atol=0)


@pytest.mark.parametrize(
    "kwargs,field", [(dict(algorithm="lu"), "algorithm"), (dict(aba_min_batch=-1), "aba_min_batch")]
)
def test_invalid_algorithm_options_raise(kwargs, field):
    with pytest.raises(ValueError, match=field):
        SnakeDynamics(SnakeParams(), **kwargs)
    with pytest.raises(ValueError, match="algorithm"):
        SnakeDynamics(SnakeParams(kinematics="paper"), algorithm="aba")
