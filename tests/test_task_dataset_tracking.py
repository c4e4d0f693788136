"""The dataset_tracking task: row splits, config checks, database resolution, offline data."""

import pytest
import torch
from omegaconf import OmegaConf

from snake_rl.config import ConfigError, compose, validate
from snake_rl.data import DatabaseError
from snake_rl.data.cache import default_database_dir, resolve_database
from snake_rl.tasks import TASKS
from snake_rl.tasks.dataset_tracking import rows as split_rows
from tests.dataset_db import write_synthetic_database

TASK = TASKS["dataset_tracking"]


def env_cfg(**kw):
    base = dict(
        train_trajectories=None, heldout_trajectories=[-1], build_n_trajectories=8, build_overrides={}, database=None
    )
    return OmegaConf.create({**base, **kw})


def test_split_rows():
    assert split_rows(env_cfg(), 5) == ([0, 1, 2, 3], [4])
    assert split_rows(env_cfg(train_trajectories=[0], heldout_trajectories=None), 4) == ([0], [1, 2, 3])
    assert split_rows(env_cfg(train_trajectories=None, heldout_trajectories=None), 3) == ([0, 1, 2], [])
    with pytest.raises(ConfigError, match="overlap"):
        split_rows(env_cfg(train_trajectories=[0, 1], heldout_trajectories=[1]), 3)
    with pytest.raises(ConfigError, match="env.train_trajectories"):
        split_rows(env_cfg(train_trajectories=[7]), 3)


def test_cache_dir_names_the_build(monkeypatch, tmp_path):
    monkeypatch.setenv("SNAKE_RL_CACHE", str(tmp_path))
    assert default_database_dir(8) == tmp_path / "pid_db_n8"
    a = default_database_dir(8, {"controller": "pid"})
    b = default_database_dir(8, {"controller": "computed_torque"})
    assert a != b and a.name.startswith("pid_db_n8_")
    with pytest.raises(DatabaseError, match="not a database"):
        resolve_database(str(tmp_path), 8)
    with pytest.raises(DatabaseError, match="no cached database"):
        resolve_database(None, 8)  # loading never builds (tests/test_data_cache.py)


def test_config_range_checks():
    with pytest.raises(ConfigError, match="env.samples_per_episode"):
        validate(compose(["+experiment=data_driven", "env.samples_per_episode=0"]))
    with pytest.raises(ConfigError, match="env.start"):
        validate(compose(["+experiment=data_driven", "env.start=middle"]))
    with pytest.raises(Exception, match="unknown_field"):
        compose(["+experiment=data_driven", "env.unknown_field=1"])


def test_factory_and_offline_data(tmp_path):
    db_path = write_synthetic_database(tmp_path / "db", n_traj=3, n_samples=21, samples_per_episode=10)
    cfg = compose(
        [
            "+experiment=data_driven",
            f"env.database={db_path}",
            "env.samples_per_episode=5",
            "env.heldout_trajectories=[-1]",
        ]
    )
    env = TASK.make_env(cfg.env, 4, seed=0)
    assert env.batch_size == torch.Size([4]) and env.trajectories.tolist() == [0, 1]
    held = TASK.make_env(cfg.env, 2, seed=0, split="heldout")
    assert held.trajectories.tolist() == [2]
    td = TASK.offline_data(cfg, torch.device("cpu"))
    assert td.batch_size == torch.Size([2 * 20])  # the 20 transitions of each train row
    done = td["next", "done"].reshape(2, 20)
    assert done[:, 4::5].all() and done.sum() == 8  # re-sliced into episodes of 5
    # offline reward is -|x_set - x_des| (x_set = x_des in the synthetic data)
    assert torch.allclose(td["next", "reward"], torch.zeros(40, 1))
