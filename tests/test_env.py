"""Tests of the TorchRL env ``snake_rl.envs.SnakeEnv``.

Expected values come from outside the env code: a hand-written reward, ``SnakeDynamics`` run
directly (with its own, separately tested physics), energy conservation, and TorchRL's checker.
"""

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import Compose, InitTracker, RewardSum, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

from snake_rl.dynamics import SnakeDynamics, SnakeParams
from snake_rl.envs import SnakeArmConfig, SnakeEnv, gravity_torque_bound

torch.set_num_threads(1)


def _set(env, q, qd, **extra):
    """Reset every row of ``env`` to the given state (``reset(td, set_state=True)``)."""
    B = env.batch_size[0]
    td = TensorDict({"q": q, "qd": qd, **extra}, batch_size=[B])
    return env.reset(td, set_state=True)


def _step(env, action):
    """One step of every row under ``action``; returns the ``"next"`` entries."""
    return env.step(TensorDict({"action": action}, batch_size=env.batch_size))["next"]


def _zero_policy(td):
    return td.set("action", torch.zeros(*td.batch_size, td["q"].shape[-1], dtype=td["q"].dtype))


# ---------------------------------------------------------------- specs and shapes
@pytest.mark.parametrize("batch", [1, 64])
def test_check_env_specs_raw_and_transformed(batch):
    env = SnakeEnv(n_links=2, batch_size=[batch], seed=0)
    check_env_specs(env, seed=0)
    tenv = TransformedEnv(
        SnakeEnv(n_links=2, batch_size=[batch], seed=1),
        Compose(StepCounter(max_steps=2), RewardSum(), InitTracker()),
    )
    check_env_specs(tenv, seed=0)


def test_rollout_shapes_and_paper_defaults():
    env = SnakeEnv(n_links=2, batch_size=[3], seed=0)
    cfg = env.config
    assert (cfg.dt, cfg.max_steps, cfg.tau_max, cfg.w_q, cfg.w_qd, cfg.w_tau) == (0.05, 200, (5.0,) * 4, 7, 1, 0)
    assert cfg.q_target == (0.0,) * 4 and (cfg.link_length, cfg.link_mass) == (0.3, 0.5)
    td = env.rollout(4, _zero_policy)
    assert td.batch_size == (3, 4)
    assert td["observation"].shape == (3, 4, 8)  # concat(q, qd), as the paper's 8 inputs
    torch.testing.assert_close(td["observation"], torch.cat([td["q"], td["qd"]], -1))
    assert td["action"].shape == (3, 4, 4)
    for k in ("reward", "reward_q", "reward_qd", "reward_tau", "done", "terminated", "truncated", "diverged"):
        assert td["next", k].shape == (3, 4, 1), k
    assert td["next", "disturbance"].shape == (3, 4, 4)
    assert td["observation"].dtype == torch.float32


def test_ten_links():
    bound = gravity_torque_bound(SnakeParams(n_links=10))
    assert bound[1] == pytest.approx(9.81 * 0.5 * sum(0.3 * i + 0.15 for i in range(10)))  # 73.6 N m
    tau_max = [1.25 * b + 1.0 for b in bound]
    env = SnakeEnv(n_links=10, batch_size=[2], seed=0, tau_max=tau_max, extra_obs=("tip",))
    check_env_specs(env, seed=0)
    td = env.rollout(3, _zero_policy)
    assert td["observation"].shape == (2, 3, 40 + 3)
    assert td["next", "q"].shape == (2, 3, 20)
    assert not td["next", "done"].any()
    torch.testing.assert_close(env.action_spec.space.high[0], torch.tensor(tau_max))


@pytest.mark.parametrize("kinematics", ["rigid", "paper"])
def test_gravity_torque_bound_against_sampled_poses(kinematics):
    p = SnakeParams(n_links=3, link_length=[0.3, 0.2, 0.4], link_mass=[0.5, 0.7, 0.3], kinematics=kinematics)
    bound = torch.tensor(gravity_torque_bound(p), dtype=torch.float64)
    dyn = SnakeDynamics(p, dtype=torch.float64)
    q = (torch.rand(4000, 6, dtype=torch.float64, generator=torch.Generator().manual_seed(0)) * 2 - 1) * math.pi
    G = dyn.gravity(q).abs()
    assert (G <= bound + 1e-12).all()
    # attained: pitch bounds with the chain stretched along x (q = 0) ...
    torch.testing.assert_close(dyn.gravity(torch.zeros(1, 6, dtype=torch.float64))[0, 1::2], bound[1::2])
    # ... yaw bound of joint k >= 2 (rigid) once link k-1 points up and link k turns horizontal
    for k in (1, 2):
        q = torch.zeros(1, 6, dtype=torch.float64)
        q[0, 2 * k - 1], q[0, 2 * k] = math.pi / 2, math.pi / 2
        assert dyn.gravity(q)[0, 2 * k].abs().item() == pytest.approx(bound[2 * k].item(), abs=1e-9)


def test_truncation_at_max_steps_and_step_counter_resets():
    env = SnakeEnv(batch_size=[2], seed=0, max_steps=3)
    td = env.rollout(7, _zero_policy, break_when_any_done=False)
    assert not td["next", "terminated"].any()
    trunc = td["next", "truncated"].squeeze(-1)
    assert trunc[:, [2, 5]].all() and trunc.sum() == 4
    # StepCounter truncation (max_steps=None in the env) sends "_reset" masks
    tenv = TransformedEnv(SnakeEnv(batch_size=[2], seed=0, max_steps=None), StepCounter(max_steps=2))
    td = tenv.rollout(5, _zero_policy, break_when_any_done=False)
    assert td["next", "truncated"].squeeze(-1)[:, [1, 3]].all()
    assert (td["step_count"].squeeze(-1) == torch.tensor([0, 1, 0, 1, 0])).all()
    # staggered episodes (row 1 diverges at once and restarts): StepCounter sends partial masks
    tenv = TransformedEnv(SnakeEnv(batch_size=[2], seed=0, max_steps=None, qd_max=50.0), StepCounter(max_steps=3))
    start = tenv.reset(
        TensorDict({"q": torch.zeros(2, 4), "qd": torch.tensor([[0.0, 0, 0, 0], [0, 0, 80, 0]])}, batch_size=[2]),
        set_state=True,
    )  # set_state passes the TransformedEnv
    assert start["qd"][1, 2] == 80
    td = tenv.rollout(6, _zero_policy, auto_reset=False, tensordict=start, break_when_any_done=False)
    assert td["step_count"].squeeze(-1).tolist() == [[0, 1, 2, 0, 1, 2], [0, 0, 1, 2, 0, 1]]
    assert td["next", "terminated"].squeeze(-1).tolist() == [[False] * 6, [True] + [False] * 5]
    assert td["next", "truncated"].squeeze(-1).tolist() == [
        [False, False, True] * 2,
        [False, False, False, True, False, False],
    ]


# ---------------------------------------------------------------- reward and actions
def test_reward_matches_hand_computation():
    w_q, w_qd, w_tau = 7.0, 1.0, 0.25
    target = [0.1, -0.2, 0.3, 0.0]
    env = SnakeEnv(batch_size=[2], seed=0, w_q=w_q, w_qd=w_qd, w_tau=w_tau, q_target=target, dtype=torch.float64)
    env.reset()
    action = torch.tensor([[1.0, -2.0, 0.5, 3.0], [0.0, 0.0, -1.0, 0.0]], dtype=torch.float64)
    out = _step(env, action)
    for b in range(2):
        q, qd = out["q"][b].tolist(), out["qd"][b].tolist()
        e_q = sum((q[i] - target[i]) ** 2 for i in range(4))
        e_qd = sum(v * v for v in qd)
        e_tau = sum(a * a for a in action[b].tolist())
        assert out["reward_q"][b, 0].item() == pytest.approx(-w_q * e_q, rel=1e-12)
        assert out["reward_qd"][b, 0].item() == pytest.approx(-w_qd * e_qd, rel=1e-12)
        assert out["reward_tau"][b, 0].item() == pytest.approx(-w_tau * e_tau, rel=1e-12)
        assert out["reward"][b, 0].item() == pytest.approx(-(w_q * e_q + w_qd * e_qd + w_tau * e_tau), rel=1e-12)


def test_actions_are_clipped_to_tau_max():
    q0 = torch.tensor([[0.3, -0.4, 0.5, 0.2]], dtype=torch.float64)
    qd0 = torch.tensor([[0.1, 0.0, -0.2, 0.3]], dtype=torch.float64)
    env = SnakeEnv(batch_size=[1], seed=0, w_tau=1.0, dtype=torch.float64)
    _set(env, q0, qd0)
    out = _step(env, torch.tensor([[100.0, -100.0, float("nan"), 2.0]], dtype=torch.float64))
    applied = torch.tensor([[5.0, -5.0, 0.0, 2.0]], dtype=torch.float64)
    ref = SnakeDynamics(env.config.params(), dtype=torch.float64, substeps=env.config.substeps)
    q1, qd1 = ref.step(q0, qd0, applied, 0.05)
    torch.testing.assert_close(out["q"], q1)
    torch.testing.assert_close(out["qd"], qd1)
    assert out["reward_tau"].item() == pytest.approx(-(25 + 25 + 0 + 4))


# ---------------------------------------------------------------- disturbance
def test_constant_disturbance_shifts_the_equilibrium():
    """Gravity compensation holds the undisturbed arm still; with +1 N m on every coordinate it
    moves exactly as SnakeDynamics predicts for tau + 1, and holding it takes G(q) - 1."""
    kw = dict(batch_size=[1], seed=0, dtype=torch.float64)
    q0 = torch.tensor([[0.2, 0.3, -0.4, 0.5]], dtype=torch.float64)
    qd0 = torch.zeros_like(q0)
    plain, disturbed = SnakeEnv(**kw), SnakeEnv(disturbance="constant", disturbance_scale=1.0, **kw)
    ref = SnakeDynamics(plain.config.params(), dtype=torch.float64, substeps=plain.config.substeps)
    G = ref.gravity(q0)
    assert G.abs().max() < 5.0 - 1.0  # the hold torque stays inside the bound
    for env in (plain, disturbed):
        _set(env, q0, qd0)
    still = _step(plain, G)
    torch.testing.assert_close(still["q"], q0, atol=1e-12, rtol=0)
    assert still["disturbance"].abs().max() == 0
    moved = _step(disturbed, G)
    torch.testing.assert_close(moved["disturbance"], torch.ones(1, 4, dtype=torch.float64))
    q1, qd1 = ref.step(q0, qd0, G + 1.0, 0.05)
    torch.testing.assert_close(moved["q"], q1)
    torch.testing.assert_close(moved["qd"], qd1)
    assert (moved["q"] - q0).abs().max() > 1e-3
    _set(disturbed, q0, qd0)
    held = _step(disturbed, G - 1.0)  # the new equilibrium torque
    torch.testing.assert_close(held["q"], q0, atol=1e-12, rtol=0)


def test_gaussian_and_steps_disturbances():
    env = SnakeEnv(batch_size=[64], seed=0, disturbance="gaussian", disturbance_scale=0.5, max_steps=None)
    td = env.rollout(12, _zero_policy, break_when_any_done=False)  # 64 * 12 * 4 = 3072 draws
    d = td["next", "disturbance"]
    assert d.mean().abs() < 0.05 and d.std().item() == pytest.approx(0.5, rel=0.05)
    assert (d[:, 1:] != d[:, :-1]).all()
    hold = 3
    env = SnakeEnv(
        batch_size=[4],
        seed=0,
        disturbance="steps",
        disturbance_scale=[0.5, 1, 1, 2],
        disturbance_hold=hold,
        max_steps=None,
        qd_max=1e4,
    )  # no reset inside the 9 steps
    td = env.rollout(9, _zero_policy, break_when_any_done=False)
    assert not td["next", "done"].any()
    d = td["next", "disturbance"]
    for start in (0, 3, 6):
        block = d[:, start : start + hold]
        assert (block == block[:, :1]).all()  # held for `hold` steps
    assert (d[:, 3] != d[:, 2]).all() and (d[:, 6] != d[:, 5]).all()
    assert (d.abs() <= torch.tensor([0.5, 1, 1, 2])).all()


# ---------------------------------------------------------------- resets and seeding
def test_partial_reset_only_resets_masked_rows():
    env = SnakeEnv(batch_size=[4], seed=0, mass_scale_range=(0.5, 2.0), max_steps=None)
    td = env.reset()
    for _ in range(2):
        td = env.step(td.set("action", env.action_spec.rand()))["next"].clone()
    before = {k: td[k].clone() for k in ("q", "qd")}
    scales = env.core.mass_scale.clone()
    mask = torch.tensor([True, False, True, False])
    td.set("_reset", mask.unsqueeze(-1))
    out = env.reset(td)
    keep, new = ~mask, mask
    for k in ("q", "qd"):
        torch.testing.assert_close(out[k][keep], before[k][keep])
    torch.testing.assert_close(env.core.mass_scale[keep], scales[keep])
    assert (out["q"][new] != before["q"][new]).all()
    assert (out["qd"][new] == 0).all()  # init_qd_range = (0, 0)
    assert (env.core.mass_scale[new] != scales[new]).all()
    assert env.core.step_count.tolist() == [0, 2, 0, 2]
    lo, hi = env.config.init_q_range
    assert (out["q"][new] >= torch.tensor(lo)).all() and (out["q"][new] <= torch.tensor(hi)).all()


def test_seeding_reproducible():
    def run(seed):
        env = SnakeEnv(batch_size=[3], seed=seed, disturbance="gaussian", q_target_range=(-0.5, 0.5))
        torch.manual_seed(123)  # the actions of rand_action come from the global generator
        return env.rollout(3)

    a, b, c = run(7), run(7), run(8)
    torch.testing.assert_close(a["action"], b["action"])
    for k in ("q", "qd", "reward"):
        torch.testing.assert_close(a["next", k], b["next", k])
    torch.testing.assert_close(a["next", "disturbance"], b["next", "disturbance"])
    assert not torch.equal(a["q"][:, 0], c["q"][:, 0])
    env = SnakeEnv(batch_size=[3], seed=7)
    q1 = env.reset()["q"]
    env.set_seed(7)
    torch.testing.assert_close(env.reset()["q"], q1)


def test_set_state_and_random_targets():
    env = SnakeEnv(
        batch_size=[2],
        seed=0,
        q_target_range=(-0.5, [0.0, 0.5, 0.5, 0.5]),
        extra_obs=("q_target", "tip", "tip_target"),
        dtype=torch.float64,
    )
    td = env.reset()
    tgt = td["q_target"]
    assert not torch.equal(tgt[0], tgt[1]) and (tgt >= -0.5).all() and (tgt[:, 0] <= 0).all()
    q = torch.tensor([[0.0, 0.0, 0.0, 0.0], [0.1, 0.2, 0.3, 0.4]], dtype=torch.float64)
    out = _set(env, q, torch.zeros_like(q), q_target=torch.zeros_like(q))
    torch.testing.assert_close(out["q"], q)
    # rigid chain along x at q = 0: tip at (a1 + a2, 0, 0)
    torch.testing.assert_close(out["tip"][0], torch.tensor([0.6, 0.0, 0.0], dtype=torch.float64))
    torch.testing.assert_close(out["tip_target"], torch.tensor([[0.6, 0.0, 0.0]] * 2, dtype=torch.float64))
    torch.testing.assert_close(
        out["observation"], torch.cat([q, torch.zeros_like(q), out["q_target"], out["tip"], out["tip_target"]], -1)
    )
    with pytest.raises(ValueError, match="'q' and 'qd'"):
        env.reset(TensorDict({"q": q}, batch_size=[2]), set_state=True)


# ---------------------------------------------------------------- divergence
def test_divergence_flag_and_no_nan():
    # (1) a speed above qd_max: terminated, reported state finite
    env = SnakeEnv(batch_size=[2], seed=0, qd_max=50.0, divergence_penalty=10.0)
    q = torch.zeros(2, 4)
    _set(env, q, torch.tensor([[0.0, 0, 0, 0], [0, 0, 80.0, 0]]))
    out = _step(env, torch.zeros(2, 4))
    assert out["diverged"].squeeze(-1).tolist() == [False, True]
    assert out["terminated"].squeeze(-1).tolist() == [False, True]
    assert out["done"].squeeze(-1).tolist() == [False, True]
    r = out["reward_q"] + out["reward_qd"] + out["reward_tau"]
    torch.testing.assert_close(out["reward"], r - 10.0 * out["diverged"].float())
    # (2) a blow-up to non-finite numbers: the last finite state is kept, nothing is NaN / inf
    env = SnakeEnv(batch_size=[2], seed=0, qd_max=1e38, max_steps=None)  # float32: qd^2 overflows
    qd = torch.tensor([[0.0, 0, 0, 0], [1e30, -1e30, 1e30, 1e30]])
    start = _set(env, q + 0.3, qd)
    for _ in range(3):  # stepping on without a reset: the diverged row stays frozen and flagged
        out = _step(env, torch.zeros(2, 4))
        assert all(torch.isfinite(v.float()).all() for v in out.values(True, True))
        assert out["diverged"].squeeze(-1).tolist() == [False, True]
        torch.testing.assert_close(out["q"][1], start["q"][1])
        torch.testing.assert_close(out["qd"][1], start["qd"][1])
        assert out["reward"][1].item() > -torch.finfo(torch.float32).max
    # a rollout resets the diverged row (a "_reset" mask) and goes on
    td = env.rollout(3, _zero_policy, break_when_any_done=False, auto_reset=False, tensordict=_set(env, q + 0.3, qd))
    assert all(torch.isfinite(v.float()).all() for v in td.values(True, True))
    assert td["next", "diverged"].squeeze(-1).tolist() == [[False] * 3, [True, False, False]]
    assert (td["next", "qd"][1, 1:].abs() < 100).all()


def test_blow_up_with_paper_kinematics_is_contained():
    """The paper model's Cholesky solve raises on a non-finite stage; the env isolates that row."""
    env = SnakeEnv(
        batch_size=[3], seed=0, kinematics="paper", qd_max=1e38, max_steps=None, joints="light", wrap_angles=False
    )
    q = torch.full((3, 4), 0.2)
    qd = torch.tensor([[0.0, 0, 0, 0], [1e30, 1e30, -1e30, 1e30], [0.5, 0, 0, 0]])
    _set(env, q, qd)
    out = _step(env, torch.zeros(3, 4))
    assert out["diverged"].squeeze(-1).tolist() == [False, True, False]
    assert all(torch.isfinite(v.float()).all() for v in out.values(True, True))
    ref = SnakeDynamics(SnakeParams(n_links=2, kinematics="paper"), dtype=torch.float32, substeps=10)
    q1, qd1 = ref.step(q[[0, 2]], qd[[0, 2]], torch.zeros(2, 4), 0.05)
    torch.testing.assert_close(out["q"][[0, 2]], q1)
    torch.testing.assert_close(out["qd"][[0, 2]], qd1)


# ---------------------------------------------------------------- physics through the env
def test_model_scaling_changes_dynamics_per_env():
    env = SnakeEnv(
        batch_size=[3],
        seed=0,
        mass_scale_range=(0.5, 2.0),
        length_scale_range=(0.8, 1.25),
        extra_obs=("mass_scale", "length_scale", "tip"),
        dtype=torch.float64,
    )
    env.reset()
    ms, ls = env.core.mass_scale.clone(), env.core.length_scale.clone()
    assert ((ms >= 0.5) & (ms <= 2.0)).all() and ((ls >= 0.8) & (ls <= 1.25)).all()
    assert len({tuple(r) for r in ms.tolist()}) == 3
    q0 = torch.tensor([[0.2, 0.5, -0.3, 0.4]] * 3, dtype=torch.float64)
    qd0 = torch.zeros_like(q0)
    out0 = _set(env, q0, qd0)  # a reset: new scales
    ms, ls = env.core.mass_scale, env.core.length_scale
    torch.testing.assert_close(out0["mass_scale"], ms)
    torch.testing.assert_close(out0["length_scale"], ls)
    action = torch.tensor([[1.0, 2.0, -1.0, 0.5]] * 3, dtype=torch.float64)
    out = _step(env, action)
    for b in range(3):
        params = SnakeParams(
            n_links=2,
            link_length=(0.3 * ls[b]).tolist(),
            link_mass=(0.5 * ms[b]).tolist(),
            armature=env.config.armature,
            damping=env.config.damping,
        )
        ref = SnakeDynamics(params, dtype=torch.float64, substeps=env.config.substeps)
        q1, qd1 = ref.step(q0[b : b + 1], qd0[b : b + 1], action[b : b + 1], 0.05)
        torch.testing.assert_close(out["q"][b : b + 1], q1)
        torch.testing.assert_close(out["qd"][b : b + 1], qd1)
        torch.testing.assert_close(out["tip"][b : b + 1], ref.tip_position(q1))
    assert not torch.allclose(out["q"][0], out["q"][1])


@pytest.mark.parametrize("gravity, tol", [(0.0, 1e-6), (9.81, 1e-3)])  # measured: 1e-9, 1.6e-4
def test_energy_conserved_without_torque_and_damping(gravity, tol):
    env = SnakeEnv(
        batch_size=[4],
        seed=3,
        gravity=gravity,
        init_qd_range=(-2.0, 2.0),
        max_steps=None,
        dtype=torch.float64,
        joints="light",
        wrap_angles=False,
    )
    td = env.reset()
    e0 = env.dynamics.energy(td["q"], td["qd"])
    scale = e0.abs() + env.dynamics.energy(td["q"], torch.zeros_like(td["qd"])).abs() + 1e-3
    for _ in range(10):  # 0.5 s
        out = _step(env, torch.zeros(4, 4, dtype=torch.float64))
    e1 = env.dynamics.energy(out["q"], out["qd"])
    assert (out["qd"] - td["qd"]).abs().max() > 0.1
    assert ((e1 - e0).abs() / scale).max() < tol
    env = SnakeEnv(
        batch_size=[4],
        seed=3,
        gravity=gravity,
        init_qd_range=(-2.0, 2.0),
        damping=0.05,
        max_steps=None,
        dtype=torch.float64,
        joints="light",
        wrap_angles=False,
    )
    td = env.reset()
    for _ in range(5):
        out = _step(env, torch.zeros(4, 4, dtype=torch.float64))
    assert (env.dynamics.energy(out["q"], out["qd"]) < env.dynamics.energy(td["q"], td["qd"])).all()


# ---------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(n_links=0), "n_links"),
        (dict(dt=0.0), "dt"),
        (dict(max_steps=0), "max_steps"),
        (dict(tau_max=-1.0), "tau_max"),
        (dict(tau_max=[1.0, 2.0]), "tau_max"),
        (dict(w_q=-1.0), "w_q"),
        (dict(w_tau=float("nan")), "w_tau"),
        (dict(init_q_range=(1.0, -1.0)), "init_q_range"),
        (dict(init_qd_range=(0.0,)), "init_qd_range"),
        (dict(q_target_range=(0.0, float("inf"))), "q_target_range"),
        (dict(qd_max=0.0), "qd_max"),
        (dict(extra_obs=("pixels",)), "extra_obs"),
        (dict(link_length=-0.3), "link_length"),
        (dict(link_mass=0.0), "link_mass"),
        (dict(gravity=-9.81), "gravity"),
        (dict(kinematics="soft"), "kinematics"),
        (dict(integrator="euler"), "integrator"),
        (dict(substeps=0), "substeps"),
        (dict(disturbance="random"), "disturbance"),
        (dict(disturbance_scale=-1.0), "disturbance_scale"),
        (dict(disturbance_hold=0), "disturbance_hold"),
        (dict(mass_scale_range=(0.0, 1.0)), "mass_scale_range"),
        (dict(length_scale_range=(1.2, 1.1)), "length_scale_range"),
        (dict(compile_dynamics="yes"), "compile_dynamics"),
        (dict(wrap_angles="yes"), "wrap_angles"),
        (dict(obs_q_scale=0.0), "obs_q_scale"),
        (dict(obs_qd_scale=math.inf), "obs_qd_scale"),
        (dict(dtype=torch.float16), "dtype"),
        (dict(device="gpu0"), "device"),
        (dict(seed=1.5), "seed"),
        (dict(batch_size=[2, 3]), "batch_size"),
        (dict(batch_size=0), "batch_size"),
    ],
)
def test_bad_options_raise_naming_the_option(kwargs, name):
    with pytest.raises(ValueError, match=name):
        SnakeEnv(**kwargs)


def test_fixed_observation_scale_in_both_envs():
    """obs_q_scale / obs_qd_scale divide the observation's q and qd parts only, in SnakeEnv and SnakeArm-v0."""
    import gymnasium as gym
    import numpy as np

    task = dict(extra_obs=("q_target",), q_target=0.2)
    kw = dict(obs_q_scale=0.07, obs_qd_scale=0.3, **task)
    plain, scaled = SnakeEnv(batch_size=[3], seed=4, **task), SnakeEnv(batch_size=[3], seed=4, **kw)
    td0 = plain.reset()
    td1 = scaled.reset()
    action = torch.full((3, 4), 1.5)
    n0 = plain.step(td0.set("action", action))["next"]
    n1 = scaled.step(td1.set("action", action))["next"]
    torch.testing.assert_close(n1["q"], n0["q"])
    torch.testing.assert_close(n1["reward"], n0["reward"])
    torch.testing.assert_close(n1["observation"][:, :4], n0["q"] / 0.07)
    torch.testing.assert_close(n1["observation"][:, 4:8], n0["qd"] / 0.3)
    torch.testing.assert_close(n1["observation"][:, 8:], n1["q_target"])
    genv = gym.make("snake_rl/SnakeArm-v0", **kw)
    q0, qd0 = np.array([0.1, -0.2, 0.3, 0.05]), np.array([0.5, 0.0, -1.0, 2.0])
    obs, _ = genv.reset(seed=0, options={"q": q0, "qd": qd0})
    np.testing.assert_allclose(obs, np.concatenate([q0 / 0.07, qd0 / 0.3, np.full(4, 0.2)]), rtol=1e-6)


def test_config_object_and_sequences():
    cfg = SnakeArmConfig(n_links=3, tau_max=[1.0] * 6, init_q_range=[[-0.1] * 6, [0.1] * 6], extra_obs=["tip"])
    env = SnakeEnv(config=cfg, batch_size=2, seed=0)
    assert env.action_spec.shape == (2, 6) and math.isclose(env.action_spec.space.high.max().item(), 1.0)
    assert env.observation_spec["observation"].shape == (2, 12 + 3)
    with pytest.raises(ValueError, match="config"):
        SnakeEnv(config=cfg, n_links=2)


def test_wrap_angles_same_motion_modulo_two_pi_and_wrapped_reward():
    # two arms from the same pose, one started 2 pi further in every joint: with wrap_angles both
    # follow the same motion (the dynamics are 2 pi periodic), report q in (-pi, pi] and the reward
    # of the wrapped angle error, computed here independently with atan2(sin, cos)
    kw = dict(batch_size=[2], dtype=torch.float64, damping=0.1, armature=0.05)
    q0 = torch.tensor(
        [[2.9, -1.0, 3.1, 0.4], [2.9 + 2 * math.pi, -1.0 - 2 * math.pi, 3.1, 0.4 + 4 * math.pi]], dtype=torch.float64
    )
    qd0 = torch.tensor([[4.0, 1.0, 6.0, -2.0]] * 2, dtype=torch.float64)
    plain = SnakeEnv(seed=0, wrap_angles=False, **kw)
    wrapped = SnakeEnv(seed=0, wrap_angles=True, q_target=[0.2, 0.0, -3.0, 0.0], **kw)
    state = TensorDict({"q": q0, "qd": qd0}, batch_size=[2])
    plain.reset(state.clone(), set_state=True)
    td_w = wrapped.reset(state.clone(), set_state=True)
    assert (td_w["q"][0] - td_w["q"][1]).abs().max() < 1e-12
    target = torch.tensor([0.2, 0.0, -3.0, 0.0], dtype=torch.float64)
    action = torch.tensor([[2.0, -1.0, 1.5, 0.5]] * 2, dtype=torch.float64)
    for _ in range(10):
        p, w = _step(plain, action), _step(wrapped, action)
        q_ref = torch.atan2(p["q"].sin(), p["q"].cos())  # the plain env's q, wrapped independently
        assert torch.allclose(w["q"], q_ref, atol=1e-9) and torch.allclose(w["qd"], p["qd"], atol=1e-9)
        assert w["q"].abs().max() <= math.pi
        err = torch.atan2((q_ref - target).sin(), (q_ref - target).cos())
        expected = -(7.0 * err.square().sum(-1) + w["qd"].square().sum(-1))
        assert torch.allclose(w["reward"].squeeze(-1), expected, rtol=1e-9)
        assert torch.allclose(w["reward"][0], w["reward"][1])
    assert p["q"].abs().max() > math.pi  # the plain env's q wound past pi: the test saw a wrap


def test_random_rollout_of_the_defaults_does_not_diverge():
    """The README's snippet: the default (geared) arm survives 200 steps of random torques; the
    paper's light joints do not (the reason the defaults are the geared ones)."""
    torch.manual_seed(0)
    td = SnakeEnv(n_links=2, batch_size=[64], seed=0).rollout(200)
    assert td.shape == torch.Size([64, 200]) and not td["next", "diverged"].any()
    # 50 steps are enough to show it, at a quarter of the cost of 200
    light = SnakeEnv(n_links=2, batch_size=[64], seed=0, joints="light").rollout(50, break_when_any_done=False)
    assert light["next", "diverged"].float().mean() > 0.05
