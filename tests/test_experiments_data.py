"""The data-driven experiments end to end with tiny budgets on a synthetic database."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml

from snake_rl.cli import paper_tables as report
from snake_rl.config import compose
from snake_rl.data import load_database
from tests.dataset_db import write_synthetic_database

ROOT = Path(__file__).resolve().parents[1]
TINY = [
    "train.episodes=2",
    "train.num_envs=2",
    "train.updates_per_batch=3",
    "train.warmup_frames=10",
    "train.eval_at=[0,2]",
    "train.checkpoint_every=0",
    "train.progress=false",
    "train.plots=false",
    "env.heldout_trajectories=[-1]",
    "agent.batch_size=16",
]


@pytest.fixture(scope="module")
def database(tmp_path_factory):
    # T = 101 samples: 100 transitions, enough for the paper's 100 samples per episode
    return write_synthetic_database(
        tmp_path_factory.mktemp("db") / "db", n_traj=3, n_samples=101, samples_per_episode=100
    )


def test_data_driven_composes_with_paper_settings():
    cfg = compose(["+experiment=data_driven"])
    assert cfg.env.kind == "dataset_tracking" and cfg.env.samples_per_episode == 100
    assert cfg.train.episodes == 3000 and list(cfg.train.eval_at) == [12, 1000, 3000]
    assert list(cfg.network.actor_layers) == [128, 200] and list(cfg.network.actor_extra_hidden) == []


def test_data_driven_tiny_run_writes_dataset_metrics(database, tmp_path):
    from snake_rl.training import train

    cfg = compose(["+experiment=data_driven", f"env.database={database}", *TINY])
    summary = train(cfg, str(tmp_path))
    assert summary["episodes"] == 2
    rows = report.read_eval_csv(tmp_path / "eval.csv")
    assert sorted(rows) == [0, 2]
    # the PID column is |x_meas - x_des| over the train rows (0, 1), computed here independently
    s = load_database(database).samples
    pid = (s["x_meas"][:2] - s["x_des"][:2]).norm(dim=-1).to(torch.float64)
    assert rows[2]["pid_mean_error"] == pytest.approx(float(pid.mean()), rel=1e-5)
    assert rows[2]["pid_error_var"] == pytest.approx(float(pid.var(unbiased=False)), rel=1e-4)
    held = (s["x_meas"][2] - s["x_des"][2]).norm(dim=-1).to(torch.float64)
    assert rows[2]["heldout_pid_mean_error"] == pytest.approx(float(held.mean()), rel=1e-5)
    assert 0 < rows[2]["mean_error"] < 10
    text = report.build_report(tmp_path)
    assert "| Average (m), paper | 0.0119 |" in text
    # Figure 12 of every evaluation, named after the training episode it was made at
    assert sorted(p.name for p in (tmp_path / "figures").glob("fig12_*.png")) == [
        "fig12_ep0_row0.png",
        "fig12_ep2_row0.png",
    ]


def test_ablation_layers_sweep_runs_four_groups(database, tmp_path):
    sweep = tmp_path / "sweep"
    env = {**os.environ, "WANDB_MODE": "disabled", "MPLBACKEND": "Agg", "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable,
        "-m",
        "snake_rl.train",
        "+experiment=ablation_layers",
        f"env.database={database}",
        *TINY,
        f"hydra.sweep.dir={sweep}",
    ]
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    runs = sorted(p for p in sweep.iterdir() if (p / "eval.csv").is_file())
    assert [p.name for p in runs] == ["0", "1", "2", "3"]
    settings = []
    for p in runs:
        cfg = yaml.safe_load((p / ".hydra" / "config.yaml").read_text())
        settings.append((cfg["env"]["samples_per_episode"], cfg["network"]["actor_extra_hidden"]))
    assert settings == [(100, []), (10, []), (10, [150]), (100, [150])]
    out = report.main([str(sweep)])
    t3 = out.read_text().split("## Table 3")[1]
    ours = next(line for line in t3.splitlines() if line.startswith("| Average (m), ours"))
    assert "–" not in ours  # all four groups filled
