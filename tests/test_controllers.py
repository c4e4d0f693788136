"""Controller laws (PID, computed torque, BPNN-PID) checked against hand-derived values."""

import math

import pytest
import torch

from snake_rl.controllers import PID, ComputedTorque
from snake_rl.controllers.bpnn_pid import BPNNPID, BPNNConfig
from snake_rl.dynamics import SnakeDynamics, SnakeParams

DT = 0.01


def two_link():
    return SnakeDynamics(SnakeParams(n_links=2, link_length=0.3, link_mass=0.5))


def inputs(B=3, n=4, seed=0):
    g = torch.Generator().manual_seed(seed)
    r = lambda: 0.3 * torch.randn(B, n, generator=g, dtype=torch.float64)  # noqa: E731
    state = {"q": r(), "qd": r(), "t": torch.zeros(B, dtype=torch.float64)}
    ref = {"q_ref": r(), "qd_ref": r(), "qdd_ref": r()}
    return state, ref


def test_plain_pid_matches_hand_computed_law():
    state, ref = inputs()
    kp, ki, kd = torch.tensor([1.0, 2.0, 3.0, 4.0]), 5.0, 0.5
    pid = PID(4, kp=kp, ki=ki, kd=kd, dt=DT, tau_max=math.inf, anti_windup="none")
    pid.reset(3)
    e, de = ref["q_ref"] - state["q"], ref["qd_ref"] - state["qd"]
    tau1 = pid(state, ref)
    torch.testing.assert_close(tau1, kp.double() * e + kd * de)
    tau2 = pid(state, ref)  # the integral of one step is now in
    torch.testing.assert_close(tau2, kp.double() * e + kd * de + DT * ki * e)


def test_model_pid_weights_by_inertia_and_adds_gravity():
    dyn = two_link()
    state, ref = inputs()
    pid = PID(4, kp=100.0, ki=0.0, kd=20.0, dt=DT, tau_max=math.inf, model=dyn)
    pid.reset(3)
    v = 100.0 * (ref["q_ref"] - state["q"]) + 20.0 * (ref["qd_ref"] - state["qd"])
    expected = (dyn.mass_matrix(state["q"]) @ v.unsqueeze(-1)).squeeze(-1) + dyn.gravity(state["q"])
    torch.testing.assert_close(pid(state, ref), expected)


def test_saturation_and_anti_windup():
    state, ref = inputs(B=2)
    ref["q_ref"] = state["q"] + 1.0  # a large persistent error
    ref["qd_ref"] = state["qd"]
    results = {}
    for mode in ("none", "clamp", "back_calculation"):
        pid = PID(4, kp=5.0, ki=10.0, kd=0.0, dt=DT, tau_max=2.0, anti_windup=mode, i_max=1.5, k_b=10.0)
        pid.reset(2)
        for _ in range(300):
            tau = pid(state, ref)
            assert float(tau.abs().max()) <= 2.0 + 1e-12
        results[mode] = pid.integral
    torch.testing.assert_close(results["none"], torch.full((2, 4), 300 * DT * 10.0, dtype=torch.float64))  # 3 s x 10
    assert float(results["clamp"].max()) == pytest.approx(1.5)
    # back-calculation: I settles where Ki e = k_b (u - tau): I = tau_max - kp e + Ki e / k_b - ... = -2.0
    u_minus_tau = 10.0 * 1.0 / 10.0
    assert float(results["back_calculation"].max()) == pytest.approx(2.0 + u_minus_tau - 5.0, abs=1e-3)


def test_interface_errors():
    pid = PID(4)
    state, ref = inputs()
    with pytest.raises(RuntimeError, match="reset"):
        pid(state, ref)
    pid.reset(2)
    with pytest.raises(ValueError, match=r"state\['q'\]"):
        pid(state, ref)
    with pytest.raises(ValueError, match="tau_max"):
        PID(4, tau_max=0.0)
    with pytest.raises(ValueError, match="kp"):
        PID(4, kp=[1.0, 2.0])
    with pytest.raises(ValueError, match="anti_windup"):
        PID(4, anti_windup="conditional")
    with pytest.raises(ValueError, match="need a model"):
        PID(4, gravity_compensation=True)
    with pytest.raises(ValueError, match="batch_size"):
        pid.reset(0)


def test_computed_torque_is_inverse_dynamics_of_the_pd_acceleration():
    dyn = two_link()
    state, ref = inputs()
    ct = ComputedTorque(dyn, kp=100.0, kd=20.0, dt=DT, tau_max=math.inf)
    ct.reset(3)
    tau = ct(state, ref)
    qdd = dyn.forward_dynamics(state["q"], state["qd"], tau)  # the plant's acceleration under that torque
    v = ref["qdd_ref"] + 20.0 * (ref["qd_ref"] - state["qd"]) + 100.0 * (ref["q_ref"] - state["q"])
    torch.testing.assert_close(qdd, v)


def _surrogate_grads(ctrl: BPNNPID, e_now: torch.Tensor):
    """Autograd of L = -(e/s) sum_l dK_l O3_l over the stored forward pass: -dL/dW is the BPNN update."""
    x, o2, net3, dk = ctrl._prev
    w1 = ctrl.w1.clone().requires_grad_(True)
    w2 = ctrl.w2.clone().requires_grad_(True)
    o2_ = torch.tanh((w1 @ x.unsqueeze(-1)).squeeze(-1))
    o3 = 0.5 * (1 + torch.tanh((w2 @ o2_.unsqueeze(-1)).squeeze(-1)))
    L = -((e_now / ctrl.config.error_scale).unsqueeze(-1) * dk * o3).sum()
    g1, g2 = torch.autograd.grad(L, (w1, w2))
    return -g1, -g2


def test_bpnn_update_is_gradient_of_the_documented_loss():
    state, ref = inputs(B=2)
    cfg = BPNNConfig(lr=0.3, momentum=0.0, error_scale=0.1)
    ctrl = BPNNPID(4, cfg, dt=DT, tau_max=math.inf)
    ctrl.reset(2)
    ctrl(state, ref)
    state2 = {**state, "q": state["q"] + 0.01}
    ctrl(state2, ref)  # second call: the first learning step
    state3 = {**state, "q": state["q"] + 0.03}
    w1, w2 = ctrl.w1.clone(), ctrl.w2.clone()
    g1, g2 = _surrogate_grads(ctrl, ref["q_ref"] - state3["q"])
    ctrl(state3, ref)
    torch.testing.assert_close(ctrl.w1 - w1, 0.3 * g1)
    torch.testing.assert_close(ctrl.w2 - w2, 0.3 * g2)


def test_bpnn_gains_bounded_and_frozen_without_learning():
    state, ref = inputs(B=2)
    cfg = BPNNConfig(kp_min=10.0, kp_max=50.0, ki_max=5.0, kd_min=1.0, kd_max=2.0, lr=0.0)
    ctrl = BPNNPID(4, cfg, dt=DT, tau_max=math.inf, lr=torch.tensor([0.0, 0.5]))
    ctrl.reset(2)
    for k in range(20):
        state = {**state, "q": state["q"] + 0.01 * k}
        ctrl(state, ref)
        assert bool((ctrl.gains >= torch.tensor([10.0, 0.0, 1.0], dtype=torch.float64)).all())
        assert bool((ctrl.gains <= torch.tensor([50.0, 5.0, 2.0], dtype=torch.float64)).all())
    init = ctrl.w1_init.expand_as(ctrl.w1[0])
    torch.testing.assert_close(ctrl.w1[0], init)  # env 0 has lr = 0
    assert float((ctrl.w1[1] - init).abs().max()) > 1e-6


def test_bpnn_incremental_law_with_constant_gains():
    """With constant gains the increments sum to the positional PID Kp e + Ki dt sum(e) + Kd (e - e1) / dt.

    W1 = 0 makes the hidden layer output 0 whatever the inputs, so the gains are (K_min + K_max) / 2;
    lr = 0 keeps them.
    """
    state, ref = inputs(B=1)
    cfg = BPNNConfig(lr=0.0, kp_min=10.0, kp_max=20.0, ki_max=8.0, kd_min=0.0, kd_max=0.4)
    ctrl = BPNNPID(4, cfg, dt=DT, tau_max=math.inf, w1=torch.zeros(5, 4), w2=torch.ones(3, 5))
    ctrl.reset(1)
    errs, taus = [], []
    g = torch.Generator().manual_seed(1)
    for _ in range(6):
        q = state["q"] + 0.05 * torch.randn(1, 4, generator=g, dtype=torch.float64)
        taus.append(ctrl({**state, "q": q}, ref))
        errs.append(ref["q_ref"] - q)
    kp, ki, kd = 15.0, 4.0, 0.2
    torch.testing.assert_close(ctrl.gains, torch.tensor([kp, ki, kd], dtype=torch.float64).expand(1, 4, 3))
    E = torch.stack(errs)
    # bumpless start: the first step's e1 = e2 = e(0), so v(0) = Ki dt e(0)
    expected = kp * (E[-1] - E[0]) + ki * DT * E.sum(0) + kd * (E[-1] - E[-2]) / DT
    torch.testing.assert_close(taus[-1], expected)
