"""Resume: a run stopped after its checkpoint (like a kill) and resumed in a fresh process ends
with the same metrics, evaluations and parameters as the uninterrupted run with the same seed."""

import os
import subprocess
import sys

import pytest
import torch

from snake_rl.config import CONF_DIR, compose
from snake_rl.training import train
from snake_rl.training.logging import read_csv

REPO = os.path.dirname(CONF_DIR)
OVERRIDES = [
    "seed=5",
    "train.episodes=10",
    "train.num_envs=2",
    "env.max_steps=8",
    "env.tau_max=0.5",
    "env.init_q_range=[-0.2,0.2]",
    "train.checkpoint_every=4",
    "train.updates_per_batch=4",
    "train.warmup_frames=8",
    "agent.batch_size=8",
    "buffer.capacity=512",
    "train.eval_at=[0,4,8]",
    "train.eval_envs=2",
    "train.progress=false",
    "train.plots=false",
    "network.critic_obs_layers=[16,24]",
    "network.critic_action_layer=24",
    "network.actor_layers=[16,24]",
]
TIMING = ("steps_per_second", "wall_time", "cpu_time")


def _metrics(path):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in read_csv(path)]


def _params(run_dir):
    ck = torch.load(os.path.join(run_dir, "checkpoints", "last.pt"), weights_only=True)
    return ck["agent"]["loss"], ck


@pytest.mark.slow
def test_killed_and_resumed_run_equals_uninterrupted(tmp_path):
    full, killed = tmp_path / "full", tmp_path / "killed"
    train(compose(OVERRIDES), str(full))

    summary = train(compose(OVERRIDES + ["train.stop_after_episodes=6"]), str(killed))
    assert summary["killed"]
    ck_episode = torch.load(killed / "checkpoints" / "last.pt", weights_only=True)["loop"]["episodes"]
    logged = len(read_csv(killed / "metrics.csv"))
    assert ck_episode == 4 and logged == 6  # two episodes logged after the checkpoint: cut on resume

    proc = subprocess.run(
        [sys.executable, "-m", "snake_rl.train", *OVERRIDES, "resume=true", f"hydra.run.dir={killed}"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]

    assert _metrics(killed / "metrics.csv") == _metrics(full / "metrics.csv")
    assert len(read_csv(full / "metrics.csv")) == 10
    assert read_csv(killed / "eval.csv") == read_csv(full / "eval.csv")
    (p_full, ck_full), (p_res, ck_res) = _params(full), _params(killed)
    assert p_full.keys() == p_res.keys()
    for k in p_full:
        assert torch.equal(p_full[k], p_res[k]), k  # actor, critic and their targets, bit for bit
    loop = lambda ck: {k: v for k, v in ck["loop"].items() if k not in ("wall_offset", "cpu_offset")}  # noqa: E731
    assert loop(ck_res) == loop(ck_full)  # counters, reward window, evaluations, checkpoint schedule
    assert ck_res["loop"]["episodes"] == 10
