"""python -m snake_rl.evaluation on a tiny built database and a tiny trained run."""

import json

import pytest

from snake_rl.config import compose
from snake_rl.data.build import build_database, default_config


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    import torch

    from snake_rl.training import train

    root = tmp_path_factory.mktemp("cli")
    cfg = default_config()
    cfg.update({"out": str(root / "db"), "n_trajectories": 1, "duration": 4.0, "samples_per_episode": 3,
                "control_dt": 0.02, "controller": "pid", "progress": False})
    cfg["arm"] = {**cfg["arm"], "n_links": 3, "link_length": 0.35}
    torch.set_num_threads(1)
    db = build_database(cfg)
    run = root / "run"
    tcfg = compose(["+experiment=data_driven", f"env.database={db}", "env.samples_per_episode=3",
                    "env.heldout_trajectories=[-1]", "train.episodes=2", "train.num_envs=2", "train.eval_at=[2]",
                    "train.updates_per_batch=2", "train.warmup_frames=4", "agent.batch_size=4",
                    "train.checkpoint_every=0", "train.progress=false", "train.plots=false"])
    train(tcfg, str(run))
    return run


def test_closed_loop_cli(trained_run):
    from snake_rl.cli.evaluate import main

    out = main([str(trained_run), "--duration", "2", "--rows", "heldout", "--conditions", "nominal"])
    text = out.read_text()
    assert "| nominal |" in text and "desired path: regenerated" in text
    rows = json.loads(out.with_suffix(".json").read_text())
    assert rows[0]["condition"] == "nominal" and rows[0]["pid_n_samples"] == 3  # 2 s at 1 s samples
    assert rows[0]["pid_mean_error"] >= 0 and rows[0]["corrected_mean_error"] >= 0
