"""The closed-form NumPy arm and the NumPy backend of ``snake_rl/SnakeArm-v0`` against SnakeEnv / SnakeDynamics."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from tensordict import TensorDict

import snake_rl  # noqa: F401  (registers snake_rl/SnakeArm-v0)
from snake_rl.dynamics import SnakeDynamics, SnakeParams, numba_arm
from snake_rl.dynamics.numpy_arm import NumpyArm
from snake_rl.envs import SnakeEnv

ENV_ID = "snake_rl/SnakeArm-v0"
#: the Python-float kernels always; the Numba-compiled ones where Numba is installed (the dev extras have it)
JITS = [False] + ([True] if numba_arm.AVAILABLE else [])


def _params(kinematics, seed=0):
    rng = np.random.default_rng(seed)
    return SnakeParams(
        n_links=2,
        link_length=list(rng.uniform(0.1, 0.5, 2)),
        link_mass=list(rng.uniform(0.1, 1.0, 2)),
        armature=list(rng.uniform(1e-3, 0.2, 4)),
        damping=list(rng.uniform(0.0, 0.5, 4)),
        gravity=9.81,
        kinematics=kinematics,
    )


@pytest.mark.parametrize("kinematics", ["rigid", "paper"])
def test_closed_form_matches_snake_dynamics(kinematics):
    params = _params(kinematics)
    rng = np.random.default_rng(1)
    q, qd, tau = rng.uniform(-np.pi, np.pi, (200, 4)), rng.uniform(-5, 5, (200, 4)), rng.uniform(-5, 5, (200, 4))
    dyn = SnakeDynamics(params, dtype=torch.float64, algorithm="cholesky")
    arm = NumpyArm(params)
    ref = dyn.forward_dynamics(*(torch.as_tensor(x) for x in (q, qd, tau))).numpy()
    np.testing.assert_allclose(arm.forward_dynamics(q, qd, tau), ref, rtol=0, atol=1e-12 * np.abs(ref).max())
    # H qdd + bias + D qd = tau: the closed form solves the same equation as inverse dynamics
    back = dyn.inverse_dynamics(*(torch.as_tensor(x) for x in (q, qd, arm.forward_dynamics(q, qd, tau)))).numpy()
    np.testing.assert_allclose(back, tau, atol=1e-10)
    np.testing.assert_allclose(arm.tip_position(q), dyn.tip_position(torch.as_tensor(q)).numpy(), atol=1e-14)
    for integrator in ("rk4", "semi_implicit_euler"):
        d = SnakeDynamics(params, dtype=torch.float64, integrator=integrator, substeps=3)
        a = NumpyArm(params, integrator=integrator, substeps=3)
        q1, qd1 = d.step(*(torch.as_tensor(x) for x in (q, qd, tau)), 0.02)
        q2, qd2 = a.step(q, qd, tau, 0.02)
        np.testing.assert_allclose(q2, q1.numpy(), atol=1e-12)
        np.testing.assert_allclose(qd2, qd1.numpy(), atol=1e-10)


def test_closed_form_per_row_model_scales():
    params = _params("rigid", seed=3)
    rng = np.random.default_rng(2)
    ls, ms = rng.uniform(0.7, 1.3, (50, 2)), rng.uniform(0.5, 1.5, (50, 2))
    q, qd, tau = rng.uniform(-3, 3, (50, 4)), rng.uniform(-3, 3, (50, 4)), rng.uniform(-3, 3, (50, 4))
    from snake_rl.dynamics.numpy_arm import arm_model, qdd_rigid

    model = arm_model(params, tuple(ls.T), tuple(ms.T))  # arrays as model constants: one model per row
    ours = np.stack(qdd_rigid(model, np.sin, np.cos)(*q.T[1:], *qd.T, *tau.T), -1)
    dyn = SnakeDynamics(params, dtype=torch.float64).scaled(torch.as_tensor(ls), torch.as_tensor(ms))
    ref = dyn.forward_dynamics(*(torch.as_tensor(x) for x in (q, qd, tau))).numpy()
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-12 * np.abs(ref).max())


def _episode_pair(steps=200, seed=0, jit=None, **options):
    """The same start state and actions through SnakeEnv (float64) and the numpy gym env."""
    genv = gym.make(ENV_ID, backend="numpy", max_episode_steps=steps, jit=jit, **options)
    tenv = SnakeEnv(batch_size=[1], dtype=torch.float64, seed=0, max_steps=steps, **options)
    rng = np.random.default_rng(seed)
    q0, qd0 = rng.uniform(-1.0, 1.0, 4), rng.uniform(-1.0, 1.0, 4)
    obs, _ = genv.reset(seed=seed, options={"q": q0, "qd": qd0})
    td = tenv.reset(
        TensorDict({"q": torch.tensor(q0[None]), "qd": torch.tensor(qd0[None])}, batch_size=[1]), set_state=True
    )
    task = genv.unwrapped.task
    worst = {"q": 0.0, "qd": 0.0, "reward": 0.0}
    tau_max = np.asarray(genv.unwrapped.config.tau_max)
    for t in range(steps):
        a = rng.uniform(-1.2, 1.2, 4) * tau_max  # also outside the bounds (clipped)
        obs, rew, term, trunc, info = genv.step(a.astype(np.float32))
        td = tenv.step(td.set("action", torch.tensor(a.astype(np.float32)[None], dtype=torch.float64)))["next"]
        worst["q"] = max(worst["q"], np.abs(np.array(task.q) - td["q"][0].numpy()).max())
        worst["qd"] = max(worst["qd"], np.abs(np.array(task.qd) - td["qd"][0].numpy()).max())
        worst["reward"] = max(worst["reward"], abs(rew - td["reward"].item()) / max(1.0, abs(rew)))
        assert term == td["terminated"].item(), f"terminated differs at step {t}"
        assert trunc == td["truncated"].item(), f"truncated differs at step {t}"
        np.testing.assert_allclose(info["disturbance"], td["disturbance"][0].numpy(), atol=1e-6)
        extra = td["observation"][0, 8:].numpy()
        np.testing.assert_allclose(obs[8:], extra, rtol=1e-6, atol=1e-6)
        if term:
            break
    return worst


@pytest.mark.parametrize(
    "options",
    [
        {},  # the defaults: geared joints, 4 RK4 substeps, wrapped angles
        {"joints": "light", "wrap_angles": False},  # the paper's bare arm (it diverges on random torques)
        {"kinematics": "paper", "disturbance": "constant", "disturbance_scale": 0.7, "w_tau": 0.05},
        {
            "integrator": "semi_implicit_euler",
            "substeps": 7,
            "damping": 0.2,
            "divergence_penalty": 10.0,
            "extra_obs": ("q_target", "tip", "tip_target", "mass_scale", "length_scale"),
            "q_target": 0.3,
        },
    ],
    ids=["geared", "light", "paper-disturbed", "euler-extras"],
)
@pytest.mark.parametrize("jit", JITS, ids=lambda j: "numba" if j else "python")
def test_episode_matches_snake_env_float64(options, jit):
    worst = _episode_pair(jit=jit, **options)
    assert worst["q"] < 1e-6 and worst["qd"] < 1e-6 and worst["reward"] < 1e-6, worst


def test_checker_spaces_and_backend_choice():
    env = gym.make(ENV_ID)
    assert env.unwrapped.backend == "numpy"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the checker's advice on unbounded / unnormalised boxes
        check_env(env.unwrapped)
        check_env(gym.make(ENV_ID, extra_obs=("tip", "q_target"), disturbance="gaussian").unwrapped)
    obs, info = env.reset(seed=0)
    assert obs.shape == (8,) and obs.dtype == np.float32
    assert set(info) == {"reward_q", "reward_qd", "reward_tau", "disturbance", "diverged"}
    assert gym.make(ENV_ID, n_links=3).unwrapped.backend == "torch"
    assert gym.make(ENV_ID, backend="torch").unwrapped.backend == "torch"
    with pytest.raises(ValueError, match="backend"):
        gym.make(ENV_ID, backend="jax")
    with pytest.raises(ValueError, match="n_links"):
        gym.make(ENV_ID, backend="numpy", n_links=3)
    with pytest.raises(ValueError, match="dtype"):
        gym.make(ENV_ID, backend="numpy", dtype="float32")
    with pytest.raises(ValueError, match="action"):
        env.step(np.zeros(3, np.float32))


def test_seeding_and_random_disturbances():
    def run(seed, **kw):
        env = gym.make(ENV_ID, **kw)
        out = [env.reset(seed=seed)[0]]
        out += [env.step(np.full(4, 0.5, np.float32))[0] for _ in range(30)]
        return np.array(out), env

    a, _ = run(3, disturbance="steps", disturbance_hold=5, disturbance_scale=2.0)
    b, env = run(3, disturbance="steps", disturbance_hold=5, disturbance_scale=2.0)
    c, _ = run(4, disturbance="steps", disturbance_hold=5, disturbance_scale=2.0)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    env.reset(seed=0)
    dist = np.array([env.step(np.zeros(4, np.float32))[4]["disturbance"] for _ in range(20)])
    assert np.all(np.abs(dist) <= 2.0)
    # piecewise constant: a new draw at steps 0, 5, 10, 15 only
    changes = [t for t in range(1, 20) if not np.array_equal(dist[t], dist[t - 1])]
    assert changes == [5, 10, 15]
    _, genv = run(0, disturbance="gaussian", disturbance_scale=0.3)
    g = np.array([genv.step(np.zeros(4, np.float32))[4]["disturbance"] for _ in range(400)])
    assert abs(g.std() - 0.3) < 0.03 and abs(g.mean()) < 0.03


@pytest.mark.parametrize("jit", JITS, ids=lambda j: "numba" if j else "python")
def test_divergence_terminates_and_freezes(jit):
    env = gym.make(ENV_ID, qd_max=50.0, jit=jit)
    env.reset(seed=0, options={"q": np.zeros(4), "qd": np.array([0.0, 0.0, 80.0, 0.0])})
    obs, rew, term, trunc, info = env.step(np.zeros(4, np.float32))
    assert term and not trunc and info["diverged"] and np.isfinite(obs).all() and np.isfinite(rew)
    obs2 = env.step(np.ones(4, np.float32))[0]
    np.testing.assert_array_equal(obs2, obs)  # frozen until reset, as SnakeArmCore
    # a non-finite stage (here an overflowing speed) keeps the last finite state
    env.reset(options={"q": np.zeros(4), "qd": np.array([0.0, 1e200, 0.0, 0.0])})
    obs, rew, term, _, info = env.step(np.zeros(4, np.float32))
    assert term and info["diverged"] and np.isfinite(rew)
    assert env.unwrapped.task.qd == [0.0, 1e200, 0.0, 0.0] and env.unwrapped.task.q == [0.0] * 4
    with pytest.raises(ValueError, match="reset options"):
        env.reset(options={"tau": 1.0})
    with pytest.raises(ValueError, match="q must have shape"):
        env.reset(options={"q": np.zeros(3)})


@pytest.mark.skipif(not numba_arm.AVAILABLE, reason="numba is not installed")
def test_numba_transition_equals_python_one():
    """The compiled step is the Python one compiled: the same numbers on random states, NaN and huge actions."""
    from snake_rl.envs.config import SnakeArmConfig
    from snake_rl.envs.gym_numpy import NumpyArmTask

    rng = np.random.default_rng(5)
    for options in ({}, {"kinematics": "paper", "integrator": "semi_implicit_euler", "wrap_angles": False}):
        cfg = SnakeArmConfig(max_steps=None, w_tau=0.1, disturbance="gaussian", **options)
        tasks = [NumpyArmTask(cfg, jit=j) for j in (False, True)]
        assert [t.jit for t in tasks] == [False, True]
        for trial in range(20):
            q, qd = rng.uniform(-3, 3, 4), rng.uniform(-8, 8, 4)
            action = rng.uniform(-9, 9, 4).tolist()
            action[trial % 4] = [np.nan, 1e30, -np.inf, 2.0][trial % 4]
            outs = []
            for t in tasks:
                t.reset(np.random.default_rng(trial), q=q, qd=qd)
                r, term = t.step(action, np.random.default_rng(trial))
                outs.append((t.q + t.qd, r, term, t.info))
            np.testing.assert_allclose(outs[1][0], outs[0][0], rtol=1e-12, atol=1e-12)
            assert outs[1][1] == pytest.approx(outs[0][1], rel=1e-12) and outs[1][2] == outs[0][2]
            assert outs[1][3]["diverged"] == outs[0][3]["diverged"]


def test_jit_option_is_checked():
    with pytest.raises(ValueError, match="jit"):
        gym.make(ENV_ID, jit="yes")
    with pytest.raises(ValueError, match="backend='numpy'"):
        gym.make(ENV_ID, backend="torch", jit=True)
    assert gym.make(ENV_ID, jit=False).unwrapped.task.jit is False
    assert gym.make(ENV_ID).unwrapped.task.jit is numba_arm.AVAILABLE  # None: Numba when installed


def test_model_randomization_draws_scales_per_episode():
    env = gym.make(
        ENV_ID,
        mass_scale_range=(0.5, 1.5),
        length_scale_range=(0.8, 1.2),
        extra_obs=("mass_scale", "length_scale", "tip"),
    )
    scales = []
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        ms, ls = obs[8:10], obs[10:12]
        assert np.all((ms >= 0.5) & (ms <= 1.5)) and np.all((ls >= 0.8) & (ls <= 1.2))
        task = env.unwrapped.task
        dyn = SnakeDynamics(task.params, dtype=torch.float64).scaled(
            torch.tensor(task.length_scale), torch.tensor(task.mass_scale)
        )
        np.testing.assert_allclose(obs[12:15], dyn.tip_position(torch.tensor(task.q)).numpy(), rtol=1e-6, atol=1e-7)
        scales.append(ms)
    assert len({tuple(s) for s in scales}) == 5


# ---------------------------------------------------------------------- gym.make_vec: the batched torch env
def test_make_vec_matches_single_envs_and_next_step_autoreset():
    from gymnasium.vector import AutoresetMode

    from snake_rl.envs.gym_vector import SnakeArmVectorEnv

    n, T = 3, 4
    venv = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", max_episode_steps=T)
    assert isinstance(venv, SnakeArmVectorEnv) and venv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert isinstance(gym.make_vec(ENV_ID, num_envs=2), SnakeArmVectorEnv)  # the registered default
    assert venv.single_observation_space.shape == (8,) and venv.action_space.shape == (n, 4)
    rng = np.random.default_rng(0)
    q0, qd0 = rng.uniform(-1, 1, (n, 4)), rng.uniform(-1, 1, (n, 4))
    obs, info = venv.reset(seed=0, options={"q": q0, "qd": qd0})
    assert obs.dtype == np.float32 and obs in venv.observation_space and info["_reward_q"].all()
    singles = [gym.make(ENV_ID, backend="torch", max_episode_steps=T) for _ in range(n)]
    for i, env in enumerate(singles):
        env.reset(seed=i, options={"q": q0[i], "qd": qd0[i]})
    for t in range(T):
        a = rng.uniform(-5, 5, (n, 4)).astype(np.float32)
        obs, rew, term, trunc, info = venv.step(a)
        for i, env in enumerate(singles):
            o, r, te, tr, inf = env.step(a[i])
            np.testing.assert_allclose(obs[i], o, rtol=1e-5, atol=1e-6)
            assert rew[i] == pytest.approx(r, rel=1e-5) and term[i] == te and trunc[i] == tr
            assert info["reward_q"][i] == pytest.approx(inf["reward_q"], rel=1e-5)
    assert trunc.all() and not term.any()
    # the next step only resets: reward 0, flags False, a fresh start inside init_q_range
    obs, rew, term, trunc, info = venv.step(np.full((n, 4), 5.0, np.float32))
    assert (rew == 0).all() and not term.any() and not trunc.any()
    assert np.all(np.abs(obs[:, :4]) <= 1.0) and np.all(obs[:, 4:] == 0.0)
    obs, rew, term, trunc, _ = venv.step(np.zeros((n, 4), np.float32))
    assert (rew < 0).all() and not trunc.any()


def test_make_vec_divergence_same_step_disabled_and_seeding():
    kw = dict(num_envs=2, vectorization_mode="vector_entry_point", qd_max=50.0)
    qd = np.array([[0.0, 0.0, 80.0, 0.0], [0.0] * 4])
    venv = gym.make_vec(ENV_ID, autoreset_mode="SameStep", **kw)
    venv.reset(seed=0, options={"q": np.zeros((2, 4)), "qd": qd})
    obs, rew, term, trunc, info = venv.step(np.zeros((2, 4), np.float32))
    assert term.tolist() == [True, False] and info["_final_obs"].tolist() == [True, False]
    assert info["final_obs"][0][6] > 50.0 and abs(obs[0, 6]) == 0.0  # reset at once (init qd = 0)
    assert info["final_info"]["diverged"][0] and not info["diverged"][0]
    venv = gym.make_vec(ENV_ID, autoreset_mode="Disabled", **kw)
    venv.reset(seed=0, options={"q": np.zeros((2, 4)), "qd": qd})
    venv.step(np.zeros((2, 4), np.float32))
    _, _, term, _, info = venv.step(np.zeros((2, 4), np.float32))
    assert term[0] and info["diverged"][0]  # stays ended until reset by hand
    obs, info = venv.reset(options={"reset_mask": np.array([True, False])})
    assert not info["diverged"][0] and obs[0, 6] == 0.0
    with pytest.raises(ValueError, match="reset_mask"):
        venv.reset(options={"reset_mask": np.array([1, 0])})
    with pytest.raises(ValueError, match="actions"):
        venv.step(np.zeros((3, 4), np.float32))
    with pytest.raises(ValueError, match="autoreset_mode"):
        gym.make_vec(ENV_ID, autoreset_mode="Later", **kw)

    def rollout(seed):
        v = gym.make_vec(ENV_ID, num_envs=4, disturbance="gaussian")
        out = [v.reset(seed=seed)[0]]
        out += [v.step(np.zeros((4, 4), np.float32))[0] for _ in range(5)]
        return np.array(out)

    np.testing.assert_array_equal(rollout(1), rollout(1))
    assert not np.array_equal(rollout(1), rollout(2))


def test_make_vec_with_gymnasium_vector_wrappers():
    from gymnasium.wrappers.vector import RecordEpisodeStatistics

    venv = RecordEpisodeStatistics(gym.make_vec(ENV_ID, num_envs=3, max_episode_steps=5))
    venv.reset(seed=0)
    for t in range(5):
        _, _, _, trunc, info = venv.step(venv.action_space.sample())
    assert trunc.all() and info["_episode"].all() and (info["episode"]["l"] == 5).all()
    assert np.all(info["episode"]["r"] < 0)
