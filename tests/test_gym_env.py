"""Tests of the Gymnasium env ``snake_rl/SnakeArm-v0`` (and its agreement with ``SnakeEnv``)."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from tensordict import TensorDict

import snake_rl  # noqa: F401  (registers snake_rl/SnakeArm-v0)
from snake_rl.dynamics import SnakeDynamics, wrap_angle
from snake_rl.envs import SnakeEnv

torch.set_num_threads(1)
ENV_ID = "snake_rl/SnakeArm-v0"


def test_registered_on_import_and_checker_passes():
    assert ENV_ID in gym.registry and gym.registry[ENV_ID].max_episode_steps == 200
    env = gym.make(ENV_ID)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the checker's advice on unbounded / unnormalised boxes
        check_env(env.unwrapped)
    assert env.observation_space.shape == (8,) and env.observation_space.dtype == np.float32
    assert env.action_space.dtype == np.float32
    np.testing.assert_array_equal(env.action_space.high, np.full(4, 5.0, np.float32))
    obs, info = env.reset(seed=0)
    assert obs.dtype == np.float32 and set(info) == {"reward_q", "reward_qd", "reward_tau", "disturbance", "diverged"}


def test_time_limit_truncates_the_env_does_not():
    env = gym.make(ENV_ID, max_episode_steps=3)
    env.reset(seed=0)
    flags = [env.step(np.zeros(4, np.float32))[2:4] for _ in range(3)]
    assert flags == [(False, False), (False, False), (False, True)]
    with pytest.raises(ValueError, match="max_episode_steps"):
        gym.make(ENV_ID, max_steps=10)


def test_options_and_same_numbers_as_snake_env():
    kw = dict(n_links=3, disturbance="constant", disturbance_scale=0.5, w_tau=0.1, extra_obs=("tip",))
    genv = gym.make(ENV_ID, **kw)
    assert genv.observation_space.shape == (12 + 3,) and genv.action_space.shape == (6,)
    q0 = np.array([0.1, -0.2, 0.3, 0.1, -0.1, 0.2])
    obs, _ = genv.reset(seed=0, options={"q": q0, "qd": np.zeros(6)})
    np.testing.assert_allclose(obs[:6], q0, rtol=1e-6)
    tenv = SnakeEnv(batch_size=[1], seed=0, **kw)
    td = tenv.reset(TensorDict({"q": torch.tensor(q0[None]), "qd": torch.zeros(1, 6)}, batch_size=[1]), set_state=True)
    rng = np.random.default_rng(0)
    for _ in range(3):
        a = rng.uniform(-2, 2, 6).astype(np.float32)
        obs, rew, term, trunc, info = genv.step(a)
        td = tenv.step(td.set("action", torch.tensor(a[None])))["next"].clone()
        np.testing.assert_array_equal(obs, td["observation"][0].numpy())
        assert rew == pytest.approx(td["reward"].item(), rel=1e-6)
        assert term == td["terminated"].item()
        np.testing.assert_array_equal(info["disturbance"], np.full(6, 0.5, np.float32))
    # and both agree with the dynamics run directly (float32, the env's physics and substeps)
    cfg = genv.unwrapped.config
    dyn = SnakeDynamics(cfg.params(), dtype=torch.float32, substeps=cfg.substeps)
    genv.reset(options={"q": q0, "qd": np.zeros(6)})
    a = np.full(6, 1.0, np.float32)
    obs = genv.step(a)[0]
    q1, qd1 = dyn.step(
        torch.tensor(q0[None], dtype=torch.float32), torch.zeros(1, 6), torch.tensor(a[None]) + 0.5, 0.05
    )
    if cfg.wrap_angles:
        q1 = wrap_angle(q1)
    np.testing.assert_allclose(obs[:12], torch.cat([q1, qd1], -1)[0].numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(obs[12:], dyn.tip_position(q1)[0].numpy(), rtol=1e-5, atol=1e-6)


def test_terminates_on_divergence_with_finite_observation():
    env = gym.make(ENV_ID, qd_max=50.0)
    env.reset(seed=0, options={"q": np.zeros(4), "qd": np.array([0.0, 0.0, 80.0, 0.0])})
    obs, rew, term, trunc, info = env.step(np.zeros(4, np.float32))
    assert term and not trunc and info["diverged"]
    assert np.isfinite(obs).all() and np.isfinite(rew)
    with pytest.raises(ValueError, match="reset options"):
        env.reset(options={"tau": 1.0})


def test_torchrl_gymenv_check_env_specs():
    from torchrl.envs import GymEnv
    from torchrl.envs.utils import check_env_specs

    env = GymEnv(ENV_ID)
    check_env_specs(env, seed=0)
    td = env.rollout(3)
    assert td["observation"].shape == (3, 8)


def test_stable_baselines3_ddpg_runs():
    sb3 = pytest.importorskip("stable_baselines3")
    env = gym.make(ENV_ID)
    model = sb3.DDPG("MlpPolicy", env, learning_starts=20, batch_size=16, seed=0, verbose=0)
    model.learn(total_timesteps=50)
    action, _ = model.predict(env.reset(seed=1)[0], deterministic=True)
    assert action.shape == (4,) and np.all(np.abs(action) <= 5.0)


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_rgb_array_render_draws_the_arm(backend):
    env = gym.make("snake_rl/SnakeArm-v0", render_mode="rgb_array", backend=backend)
    env.reset(seed=0)
    first = env.render()
    for _ in range(5):
        env.step(env.action_space.high)
    frame = env.render()
    assert frame.shape[2] == 3 and frame.dtype == np.uint8 and frame.std() > 1.0  # not blank
    assert (frame != first).any()  # the arm moved
    env.close()
    with pytest.raises(ValueError, match="render_mode"):
        gym.make("snake_rl/SnakeArm-v0", render_mode="video")
