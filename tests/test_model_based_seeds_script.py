"""scripts/model_based_seeds.py: the model-based aggregation (PD level, swing, the closed-loop columns)
on a run folder written here with known evaluations, so each rule is checked against numbers
chosen by hand."""

import json
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from snake_rl.config import compose
from snake_rl.tasks import eval_seed, get_task
from tests.scripts import load_script
from tests.tiny import TINY_ARM


def _csv(path: Path, header: list[str], rows: list[list]) -> None:
    path.write_text("\n".join([",".join(header)] + [",".join(str(v) for v in r) for r in rows]) + "\n")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A fake finished run: its config (the tiny arm), eval.csv around PD + gravity's reward on the
    run's evaluation starts, metrics.csv with wall and CPU times, closed_loop.json."""
    d = tmp_path_factory.mktemp("run")
    cfg = compose(["+experiment=model_based", *TINY_ARM])
    (d / ".hydra").mkdir()
    OmegaConf.save(cfg, d / ".hydra" / "config.yaml")
    pd = get_task(cfg.env.kind).baseline_metrics(cfg, torch.device("cpu"), eval_seed(cfg))["eval_reward"]
    # episode 0 at PD level does not count (before training); 200 is below it; 400 reaches it
    evals = [(0, pd + 1.0), (200, pd - 5.0), (400, pd + 0.5), (1500, -80.0), (1600, -88.0), (1800, -84.0)]
    _csv(d / "eval.csv", ["episode", "eval_reward"], [list(e) for e in evals])
    metrics = [[ep, 2.5 * ep, 2.0 * ep, 200 * ep] for ep in (8, 200, 400, 1500, 1600, 1800)]
    _csv(d / "metrics.csv", ["episode", "wall_time", "cpu_time", "frames"], metrics)
    rows = [
        {"controller": "learned", "eval_reward": -76.5, "final_q": 0.019, "settled_frac": 1.0},
        {"controller": "pd_gravity", "eval_reward": -86.0, "final_q": 0.0, "settled_frac": 1.0},
        {"controller": "pid_gravity", "eval_reward": -85.2, "final_q": 0.004, "settled_frac": 1.0},
    ]
    (d / "closed_loop.json").write_text(json.dumps(rows))
    return d, pd


def test_pd_level_is_the_first_evaluation_after_the_start_at_pd_reward(run):
    d, pd = run
    level = load_script("model_based_seeds").pd_level(d)
    assert level["episode"] == 400 and level["pd_reward"] == pytest.approx(pd)
    assert (level["wall_s"], level["cpu_s"], level["frames"]) == (1000.0, 800.0, 80000.0)
    assert (level["last_episode"], level["run_wall_s"], level["run_cpu_s"]) == (1800, 4500.0, 3600.0)


def test_run_row_swing_over_the_last_episodes_and_the_closed_loop_columns(run):
    d, _ = run
    mod = load_script("model_based_seeds")
    row = mod.run_row(d, 300)  # evaluations at 1500, 1600, 1800: (max - min) / |mean| = 8 / 84
    assert row["swing"] == pytest.approx(8.0 / 84.0)
    assert (row["reward"], row["final_q"], row["settled"], row["pd"], row["pid"]) == (-76.5, 0.019, 1.0, -86.0, -85.2)
    assert (row["pd_episode"], row["t_pd"], row["wall"]) == (400, 1000.0, 4500.0)
    assert mod.run_row(d, 200)["swing"] == pytest.approx(4.0 / 86.0)  # 1600 and 1800 only
