"""python -m snake_rl.evaluation on a tiny built database and a tiny trained run."""

import json

import pytest

from snake_rl.config import compose
from tests.tiny import TINY_DATA_DRIVEN, tiny_pid_database


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    import torch

    from snake_rl.training import train

    root = tmp_path_factory.mktemp("cli")
    torch.set_num_threads(1)
    db = tiny_pid_database(root / "db", 1)
    run = root / "run"
    tcfg = compose([*TINY_DATA_DRIVEN, f"env.database={db}", "train.eval_at=[2]"])
    train(tcfg, str(run))
    return run


def test_closed_loop_cli(trained_run):
    from snake_rl.cli.evaluate import main

    out = main([str(trained_run), "--duration", "2", "--rows", "heldout"])
    text = out.read_text()
    assert "| row 1: " in text and "| calibrated+corrector |" in text and "plant_seed=0" in text
    res = json.loads(out.with_suffix(".json").read_text())
    assert list(res["methods"]) == ["pid", "calibrated", "corrector", "calibrated+corrector"]
    for stats in res["methods"].values():
        assert 0 <= stats["mean_error"] <= stats["rms_error"] <= stats["max_error"] and stats["effort"] > 0
    assert res["robot"]["plant_seed"] == 0 and "offset" in res["calibration"]


def test_closed_loop_cli_trajectory_file_and_second_robot(trained_run, tmp_path):
    from snake_rl.cli.evaluate import main

    spec = tmp_path / "trajs.yaml"
    spec.write_text(
        "- {name: circle, duration: 2.0, center: [0.0, 0.6, 0.0], radius: 0.05, period: 4.0}\n"
        "- {name: circle, duration: 1.0, center: [0.0, 0.5, 0.0], radius: 0.05, period: 4.0, plane: xy}\n"
    )
    out = main(
        [
            str(trained_run),
            "--trajectories",
            str(spec),
            "--plant",
            "3",
            "--seeds",
            "2",
            "--methods",
            "pid,corrector",
            "--out",
            str(tmp_path / "cl.md"),
        ]
    )
    res = json.loads(out.with_suffix(".json").read_text())
    assert [e["name"] for e in res["trajectories"]] == ["0:circle", "1:circle"]
    assert list(res["methods"]) == ["pid", "corrector"] and res["robot"]["plant_seed"] == 3
    bad = tmp_path / "bad.yaml"
    bad.write_text("- {name: circle, radius: 0.1}\n")
    with pytest.raises(SystemExit):
        main([str(trained_run), "--trajectories", str(bad)])
