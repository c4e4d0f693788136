"""DatasetTrackingEnv on a synthetic database whose samples encode their own (row, index)."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from snake_rl.envs.dataset_tracking import DatasetTrackingEnv, split_rows, workspace_box

N_TRAJ, T = 4, 30


def coded_database(n=N_TRAJ, t=T):
    """x_meas[i, k] = (i, k, 1) and x_des[i, k] = (i, k, 2): every observation names its sample."""
    i = torch.arange(n, dtype=torch.float32)[:, None].expand(n, t)
    k = torch.arange(t, dtype=torch.float32)[None, :].expand(n, t)
    x_meas = torch.stack([i, k, torch.ones_like(i)], -1)
    x_des = torch.stack([i, k, 2 * torch.ones_like(i)], -1)
    return TensorDict(x_des=x_des, x_meas=x_meas, batch_size=[n, t])


def test_check_env_specs():
    env = DatasetTrackingEnv(coded_database(), samples_per_episode=7, num_envs=3, seed=0)
    check_env_specs(env, seed=1)


def test_episode_is_consecutive_samples_of_one_trajectory_and_truncates():
    n = 7
    env = DatasetTrackingEnv(coded_database(), samples_per_episode=n, num_envs=5, seed=3)
    td = env.rollout(3 * n, break_when_any_done=False)  # auto-resets twice
    obs, nxt = td["observation"], td["next", "observation"]
    trunc = td["next", "truncated"].squeeze(-1)
    # truncated exactly at steps n-1, 2n-1, 3n-1 in every env; never terminated
    expected = torch.zeros(3 * n, dtype=torch.bool)
    expected[n - 1 :: n] = True
    assert torch.equal(trunc, expected.expand(5, -1))
    assert not td["next", "terminated"].any()
    for ep in range(3):
        window = obs[:, ep * n : (ep + 1) * n]
        assert (window[..., 0] == window[:, :1, 0]).all(), "one trajectory per episode"
        steps = window[..., 1].diff(dim=1)
        assert (steps == 1).all(), "consecutive samples"
        assert (window[:, 0, 1] <= T - 1 - n).all()
    # next observation is the next sample's measured tip, inside an episode
    inside = ~trunc
    assert torch.equal(nxt[inside][:, 1], obs[inside][:, 1] + 1)
    assert torch.equal(nxt[inside][:, 0], obs[inside][:, 0])
    # x_des is the desired tip of the same sample
    assert torch.equal(td["x_des"][..., :2], obs[..., :2])


def test_reward_is_minus_euclidean_error_to_desired():
    env = DatasetTrackingEnv(coded_database(), samples_per_episode=5, num_envs=6, seed=0)
    td = env.reset()
    # perfect correction: x_des = x_meas + (0, 0, 1)
    td["action"] = td["observation"] + torch.tensor([0.0, 0.0, 1.0])
    out = env.step(td)["next"]
    assert torch.allclose(out["reward"], torch.zeros(6, 1), atol=1e-6)
    # an arbitrary in-box action: error computed by hand from the coded sample
    td = out.clone()
    gen = torch.Generator().manual_seed(1)
    a = env.action_spec.low + (env.action_spec.high - env.action_spec.low) * torch.rand(6, 3, generator=gen)
    td["action"] = a
    want = ((a - td["x_des"]) ** 2).sum(-1, keepdim=True).sqrt()
    out = env.step(td)["next"]
    assert torch.allclose(out["reward"], -want, atol=1e-5)
    assert torch.allclose(out["error"], want, atol=1e-5)


def test_actions_are_clipped_to_the_workspace_box():
    db = coded_database()
    env = DatasetTrackingEnv(db, samples_per_episode=5, num_envs=2, workspace_margin=0.5, seed=0)
    assert torch.allclose(env.action_spec.low[0], torch.tensor([-0.5, -0.5, 0.5]))
    assert torch.allclose(env.action_spec.high[0], torch.tensor([N_TRAJ - 0.5, T - 0.5, 2.5]))
    td = env.reset()
    td["action"] = torch.full((2, 3), 1e3)
    out = env.step(td)["next"]
    clipped = env.action_spec.high
    want = ((clipped - td["x_des"]) ** 2).sum(-1, keepdim=True).sqrt()
    assert torch.allclose(out["error"], want, atol=1e-4)


def test_split_rows_and_aligned_starts():
    train, held = split_rows(N_TRAJ, heldout=[-1, 1])
    assert train == [0, 2] and held == [1, 3]
    env = DatasetTrackingEnv(
        coded_database(), trajectories=train, samples_per_episode=10, start="aligned", num_envs=64, seed=0
    )
    td = env.reset()
    rows = td["observation"][:, 0]
    assert set(rows.tolist()) == {0.0, 2.0}
    assert set(td["observation"][:, 1].tolist()) == {0.0, 10.0}  # 29 transitions: 2 whole windows


def test_partial_reset_keeps_other_envs():
    env = DatasetTrackingEnv(coded_database(), samples_per_episode=10, num_envs=4, seed=0)
    td = env.reset()
    td["action"] = torch.zeros(4, 3)
    td = env.step(td)["next"]
    before = td["observation"].clone()
    mask = torch.tensor([True, False, True, False]).unsqueeze(-1)
    env.reset(TensorDict({"_reset": mask}, batch_size=[4]))
    td["action"] = torch.zeros(4, 3)
    out = env.step(td)["next"]
    # the envs that were not reset continue their episode: next sample of the same row
    for i in (1, 3):
        assert out["observation"][i, 0] == before[i, 0] and out["observation"][i, 1] == before[i, 1] + 1
    assert not out["truncated"].any()


def test_seed_reproduces_episodes():
    a = DatasetTrackingEnv(coded_database(), samples_per_episode=5, num_envs=8, seed=11).reset()["observation"]
    b = DatasetTrackingEnv(coded_database(), samples_per_episode=5, num_envs=8, seed=11).reset()["observation"]
    assert torch.equal(a, b)


def test_reach_workspace():
    low, high = workspace_box(coded_database(), mode="reach", margin=0.1, reach=2.0)
    assert torch.allclose(high, torch.full((3,), 2.1)) and torch.allclose(low, -high)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(samples_per_episode=0), "samples_per_episode"),
        (dict(samples_per_episode=T), "samples_per_episode"),
        (dict(start="middle"), "start"),
        (dict(trajectories=[N_TRAJ]), "trajectories"),
        (dict(workspace="sphere"), "workspace"),
        (dict(workspace="reach"), "reach"),
        (dict(num_envs=0), "num_envs"),
        (dict(action_low=[0, 0, 0]), "action_low"),
    ],
)
def test_bad_arguments_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DatasetTrackingEnv(coded_database(), **{"samples_per_episode": 5, **kwargs})


def test_bad_database_raises():
    db = coded_database()
    with pytest.raises(ValueError, match="x_meas"):
        DatasetTrackingEnv(db.exclude("x_meas"))
    with pytest.raises(ValueError, match="batch dims"):
        DatasetTrackingEnv(db[0])
    with pytest.raises(ValueError, match="held"):
        split_rows(2, heldout=[0, 1])
