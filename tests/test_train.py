"""Tiny training runs: outputs of a model-based run, the budget and stop rules, offline TD3+BC,
wandb offline, and a two-job joblib sweep through the CLI."""

import csv
import glob
import os
import subprocess
import sys

import pytest
import torch

from snake_rl.config import CONF_DIR, compose
from snake_rl.tasks import TASKS
from snake_rl.training import train
from snake_rl.training.envs import make_env
from snake_rl.training.logging import METRICS_COLUMNS, read_csv
from tests.tiny import TINY_ARM

REPO = os.path.dirname(CONF_DIR)
# a small, gentle arm task: short episodes, weak torques, starts near the target
TINY = TINY_ARM


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_model_based_run_writes_all_outputs(tmp_path):
    cfg = compose(
        ["+experiment=model_based", *TINY, "train.episodes=6", "train.eval_at=[0,3]", "train.checkpoint_every=4"]
    )
    summary = train(cfg, str(tmp_path))
    rows = _rows(tmp_path / "metrics.csv")
    assert list(rows[0]) == list(METRICS_COLUMNS)
    assert [int(r["episode"]) for r in rows] == [1, 2, 3, 4, 5, 6]  # exactly the budget
    m = read_csv(tmp_path / "metrics.csv")
    assert all(1 <= r["episode_steps"] <= 8 for r in m)
    # average_reward is the trailing mean over avg_window = 5 episodes
    rewards = [r["episode_reward"] for r in m]
    assert m[5]["average_reward"] == pytest.approx(sum(rewards[1:6]) / 5, rel=1e-9)
    ev = read_csv(tmp_path / "eval.csv")
    assert [(r["episode"], r["requested"]) for r in ev] == [(0, 0), (4, 3), (6, 6)]  # eval_at + final
    assert {"eval_reward", "final_q", "final_qd", "settling_time", "settled_frac"} <= set(ev[0])
    assert all(0 <= r["settling_time"] <= 8 * 0.05 + 1e-9 for r in ev)
    for name in ("training_curves.png", "losses.png", "eval.png"):
        assert (tmp_path / name).stat().st_size > 1000
    ck = torch.load(tmp_path / "checkpoints" / "last.pt", weights_only=True)
    assert ck["loop"]["episodes"] == 6 and ck["agent"]["n_updates"] == summary["updates"] > 0
    assert ck["buffer"]["size"] == ck["buffer"]["data"]["observation"].shape[0] == summary["frames"]
    assert not glob.glob(str(tmp_path / "checkpoints" / "*.tmp*"))
    assert (tmp_path / "summary.json").exists() and summary["episodes"] == 6
    # train.keep_best: best.pt holds the agent of the evaluation with the highest eval_reward
    best = torch.load(tmp_path / "checkpoints" / "best.pt", weights_only=True)
    top = max(ev, key=lambda r: r["eval_reward"])
    assert best["episode"] == top["episode"] == summary["best_episode"]
    assert best["metrics"]["eval_reward"] == pytest.approx(top["eval_reward"])
    assert best["agent"]["n_updates"] <= ck["agent"]["n_updates"]


def test_keep_best_false_writes_no_best_checkpoint(tmp_path):
    cfg = compose(
        [
            "+experiment=model_based",
            *TINY,
            "train.episodes=2",
            "train.eval_at=[0]",
            "train.keep_best=false",
            "train.plots=false",
        ]
    )
    train(cfg, str(tmp_path))
    assert (tmp_path / "checkpoints" / "last.pt").exists() and not (tmp_path / "checkpoints" / "best.pt").exists()


def test_stop_reward_rule_stops_at_the_first_good_episode(tmp_path):
    cfg = compose([*TINY, "train.episodes=10", "train.stop_reward=-1e12", "train.eval_at=[]", "train.plots=false"])
    summary = train(cfg, str(tmp_path))
    assert summary["stopped_by_reward"] and summary["episodes"] == 1
    assert len(_rows(tmp_path / "metrics.csv")) == 1


def _random_transitions(cfg, device):
    env = make_env(cfg, 4, device, seed=123)
    with torch.no_grad():
        td = env.rollout(cfg.env.max_steps, break_when_any_done=False)  # random actions
    return td.reshape(-1)


def test_offline_td3bc_learns_from_a_task_data_set(tmp_path, monkeypatch):
    monkeypatch.setattr(TASKS["snake_arm"], "offline_data", _random_transitions)
    cfg = compose(
        [
            *TINY,
            "agent=td3bc",
            "train.offline=true",
            "train.episodes=2",
            "train.updates_per_episode=4",
            "train.eval_at=[]",
            "train.plots=false",
            "agent.batch_size=16",
        ]
    )
    summary = train(cfg, str(tmp_path))
    rows = read_csv(tmp_path / "metrics.csv")
    assert [r["env_index"] for r in rows] == [-1, -1]
    assert summary["updates"] == 8 and all(r["episode_steps"] == 8 for r in rows)


def test_wandb_offline_run_is_created_and_finished(tmp_path, monkeypatch):
    import wandb

    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    cfg = compose([*TINY, "logger=wandb", "train.episodes=2", "train.eval_at=[]", "train.plots=false"])
    train(cfg, str(tmp_path))
    runs = glob.glob(str(tmp_path / "wandb" / "offline-run-*"))
    assert len(runs) == 1 and glob.glob(os.path.join(runs[0], "*.wandb"))
    assert wandb.run is None  # finished


@pytest.mark.slow
def test_joblib_two_job_sweep(tmp_path):
    sweep = tmp_path / "sweep"
    cmd = [
        sys.executable,
        "-m",
        "snake_rl.train",
        "-m",
        "hydra/launcher=joblib",
        "hydra.launcher.n_jobs=2",
        "seed=0,1",
        "train.episodes=2",
        "train.eval_at=[]",
        "train.plots=false",
        f"hydra.sweep.dir={sweep}",
        *TINY,
    ]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    r0, r1 = (read_csv(sweep / str(i) / "metrics.csv") for i in (0, 1))
    assert len(r0) == len(r1) == 2
    assert r0[0]["episode_reward"] != r1[0]["episode_reward"]  # different seeds, different runs


def test_threads_are_set_once_and_an_evaluation_that_changes_them_is_reported(tmp_path, monkeypatch):
    # the loop sets torch's thread count once, in its set-up (snake_rl.training.threads), and never
    # again: an evaluation that changes it (as closing a TorchRL SerialEnv would) is warned about, not undone
    from snake_rl.agents import Agent

    task = TASKS["snake_arm"]
    real_set = torch.set_num_threads
    calls, seen = [], []
    update, evaluate = Agent.update_from, task.evaluate

    def spy_set(n):
        calls.append(n)
        real_set(n)

    def spy_update(self, *args, **kwargs):
        seen.append(torch.get_num_threads())
        return update(self, *args, **kwargs)

    def evaluate_then_raise_threads(*args, **kwargs):
        out = evaluate(*args, **kwargs)
        real_set(2)  # not through the spy: the loop's own calls are counted
        return out

    before = torch.get_num_threads()
    real_set(3)  # so that the run's set-up has to set its num_threads=1
    monkeypatch.setattr(torch, "set_num_threads", spy_set)
    monkeypatch.setattr(Agent, "update_from", spy_update)
    monkeypatch.setattr(task, "evaluate", evaluate_then_raise_threads)
    cfg = compose([*TINY, "num_threads=1", "train.episodes=4", "train.eval_at=[0,2]", "train.plots=false"])
    try:
        with pytest.warns(
            RuntimeWarning, match="snake_arm's evaluation changed torch's intra-op thread count from 1 to 2"
        ):
            train(cfg, str(tmp_path))
    finally:
        real_set(before)
    assert calls == [1]  # once, before the loop
    assert seen and set(seen) == {2}  # not set back after the evaluations


@pytest.mark.filterwarnings("error:.*thread count:RuntimeWarning")
def test_evaluations_keep_the_thread_count(tmp_path):
    # what lets the loop set the threads once: the tasks' evaluations (and the baseline) leave them as they are
    cfg = compose([*TINY, "num_threads=1", "train.episodes=2", "train.eval_at=[0,1]", "train.plots=false"])
    train(cfg, str(tmp_path))
    assert torch.get_num_threads() == 1


def test_only_the_threads_module_sets_threads_in_training_tasks_and_evaluation():
    import ast
    from pathlib import Path

    pkg = Path(REPO) / "snake_rl"
    found = []
    for sub in ("training", "tasks", "evaluation"):
        for path in sorted((pkg / sub).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Attribute) and node.attr in ("set_num_threads", "set_num_interop_threads"):
                    found.append(str(path.relative_to(pkg)))
    assert found == [os.path.join("training", "threads.py")]


def test_actor_out_init_bounds_the_output_layer_and_is_validated():
    from snake_rl.agents import Agent
    from snake_rl.config import validate
    from snake_rl.envs import SnakeEnv

    env = SnakeEnv(batch_size=[1])
    cfg = compose(["network.actor_out_init=3e-3"])
    agent = Agent(cfg, 8, env.action_spec_unbatched)
    last = [m for m in agent.actor.modules() if isinstance(m, torch.nn.Linear)][-1]
    assert last.weight.abs().max() <= 3e-3 and last.bias.abs().max() <= 3e-3
    default = [
        m for m in Agent(compose([]), 8, env.action_spec_unbatched).actor.modules() if isinstance(m, torch.nn.Linear)
    ][-1]
    assert default.weight.abs().max() > 3e-3  # PyTorch's default init is wider (1/sqrt(200))
    with pytest.raises(ValueError, match="network.actor_out_init"):
        validate(compose(["network.actor_out_init=-1.0"]))


def test_stored_time_limit_transitions_bootstrap_from_the_true_successor(tmp_path):
    """The transitions the loop stores at the time limit are truncated, not terminated (so the
    critic bootstraps through them), and their next observation is the arm's real successor
    state, re-simulated here from the stored state and action, not the next episode's start."""
    from snake_rl.envs.core import SnakeArmCore
    from snake_rl.training.loop import Trainer

    cfg = compose([*TINY, "env.max_steps=3", "train.warmup_frames=10000", "train.plots=false"])
    tr = Trainer(cfg, str(tmp_path))
    tr.setup()
    it = iter(tr.collector)
    tr._online_iteration(it)
    _, second = tr._online_iteration(it)
    tr.collector.shutdown()
    data = tr.rb.storage[: len(tr.rb)]
    last = data[data["next", "truncated"].squeeze(-1)]
    assert last.shape[0] == 4  # 2 envs x 2 episodes
    assert not last["next", "terminated"].any() and last["next", "done"].all()
    core = SnakeArmCore(tr.env.base_env.config, last.shape[0])
    n = core.n_dof
    core.reset(q=last["observation"][:, :n], qd=last["observation"][:, n : 2 * n])
    core.step(last["action"])
    assert torch.allclose(last["next", "observation"], core.observation()["observation"], atol=1e-5)
    # the episode after the first one starts elsewhere: no reset state leaked into "next"
    assert not torch.allclose(last["next", "observation"][:2], second["observation"][:, 0], atol=1e-3)


def test_each_task_scores_evaluations_by_its_metric():
    arm, data = TASKS["snake_arm"], TASKS["dataset_tracking"]
    assert arm.score({"eval_reward": -10.0}) > arm.score({"eval_reward": -20.0})
    assert data.score({"mean_error": 0.01}) > data.score({"mean_error": 0.02})
    assert arm.score({"eval_reward": float("nan")}) is None
    assert data.score({"eval_reward": 1.0}) is None
