"""python -m snake_rl.data.import --residual: a robot's log of the residual MDP as a residual log.

Round trip (a residual log simulated, exported as CSV / Parquet, imported: the same arrays within
float tolerance), an offline residual run trained on the imported log and scored by the offline
evaluation, the path ahead shifted from the desired column, and the refusals (one line on stderr,
exit 2, naming the row and the column)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from snake_rl.config import ConfigError
from snake_rl.data.export import export_residual_table, residual_mapping, write_columns
from snake_rl.data.importing import load_mapping, main
from snake_rl.data.residual_import import import_residual_logs
from snake_rl.data.residual_log import load_residual_log
from snake_rl.tasks import TASKS
from tests.test_residual_log import _offline
from tests.test_residual_replay import replay_log, tiny_db  # noqa: F401  (fixtures)

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def leaves(td) -> dict:
    return {k: td.get(k) for k in td.keys(include_nested=True, leaves_only=True)}


@pytest.mark.parametrize("suffix", [".csv", ".parquet", ".h5"])
def test_round_trip_gives_the_same_log(tiny_db, replay_log, tmp_path, suffix):  # noqa: F811
    pytest.importorskip({".csv": "csv", ".parquet": "pyarrow", ".h5": "h5py"}[suffix])
    table = export_residual_table(replay_log, tmp_path / f"log{suffix}")
    mapping = tmp_path / "mapping.yaml"
    mapping.write_text(yaml.safe_dump(residual_mapping(load_residual_log(replay_log))))
    argv = [str(table), "--residual", "--database", str(tiny_db), "--mapping", str(mapping)]
    assert main([*argv, "--out", str(tmp_path / "imported")]) == 0
    want, got = load_residual_log(replay_log), load_residual_log(tmp_path / "imported")
    a, b = leaves(want.transitions), leaves(got.transitions)
    assert set(a) == set(b)
    for key in a:
        assert a[key].dtype == b[key].dtype and a[key].shape == b[key].shape, key
        if a[key].is_floating_point():
            assert torch.allclose(a[key], b[key], rtol=1e-5, atol=1e-6), key
        else:
            assert torch.equal(a[key], b[key]), key
    assert got.meta["source"] == "import" and got.meta["database_config"] == want.meta["database_config"]
    assert got.meta["n_episodes"] == want.meta["n_episodes"] and got.meta["robot_time_s"] == pytest.approx(
        want.meta["robot_time_s"]
    )
    assert got.meta["excitation"]["amplitude_m"] == want.meta["excitation"]["amplitude_m"]
    assert got.meta["extra"]["import"]["ahead"] == "logged"


def test_an_offline_residual_run_trains_on_the_imported_log(tiny_db, replay_log, tmp_path):  # noqa: F811
    from snake_rl.evaluation.offline import main as offline_main
    from snake_rl.training import train

    table = export_residual_table(replay_log, tmp_path / "log.csv")
    mapping = load_mapping(_write(tmp_path / "m.yaml", residual_mapping(load_residual_log(replay_log))))
    imported = import_residual_logs([table], tmp_path / "imported", mapping, database=tiny_db)
    cfg = _offline(tiny_db, imported, "agent=mpc", "env.heldout_trajectories=[-1]")
    # an imported log's held-out rows are kept from the learner (the replay on them is its evaluation)
    whole = load_residual_log(imported).transitions.get("trajectory_id")
    data = TASKS["closed_loop_tracking"].offline_data(cfg, "cpu")
    assert data.shape[0] == int((whole != 3).sum()) < whole.shape[0] and not (data.get("trajectory_id") == 3).any()
    with pytest.raises(ConfigError, match=r"env\.heldout_trajectories"):  # rows 0, 1, 3 are the visited ones
        TASKS["closed_loop_tracking"].offline_data(
            _offline(tiny_db, imported, "env.heldout_trajectories=[0,1,3]"), "cpu"
        )
    summary = train(cfg, str(tmp_path / "run"))
    assert summary["updates"] == 1
    res = json.loads(offline_main([str(tmp_path / "run")]).with_suffix(".json").read_text())["method"]
    assert res["log"] == str(imported) and res["heldout_rows"] == [3] and res["heldout_transitions"] > 0
    assert res["learner_data"].startswith("the train rows of this log")
    # the simulated log it came from: another log to the run, the same replay numbers
    out = offline_main([str(tmp_path / "run"), "--log", str(replay_log), "--out", str(tmp_path / "sim.md")])
    sim = json.loads(out.with_suffix(".json").read_text())["method"]
    assert sim["learner_data"].startswith("another log") and sim["heldout_transitions"] == res["heldout_transitions"]
    for block in ("offsets", "predicted_next_error"):
        for key, value in res[block].items():
            assert sim[block][key] == pytest.approx(value, rel=1e-4, abs=1e-7), (block, key)


def _write(path, data):
    path.write_text(yaml.safe_dump(data))
    return path


# ----------------------------------------------------------------------------- a robot's own log
N = 30  # samples of the synthetic run
SPE = 5  # transitions per episode


def robot_log(n=N, dt=0.1):
    """One run of a 10-link arm's log: a circle, a lagging measured tip, an offset of 1 cm."""
    t = dt * np.arange(n)
    a = 2 * np.pi * t / 3.0
    x_des = np.stack([0.1 * np.cos(a), 0.6 + 0.1 * np.sin(a), np.zeros(n)], -1)
    x_meas = x_des + 0.004
    offset = 0.01 * np.stack([np.sin(3 * a), np.cos(2 * a), np.sin(a)], -1)
    cols = {"t": t}
    for key, v in (("x_des", x_des), ("x_meas", x_meas), ("offset", offset)):
        for j, axis in enumerate("xyz"):
            cols[f"{key}_{axis}"] = v[:, j].copy()
    return cols


def robot_mapping(tmp_path, **residual):
    return _write(tmp_path / "map.yaml", {"residual": {"samples_per_episode": SPE, "lookahead": [1, 2], **residual}})


def import_ok(tmp_path, cols, **residual):
    log = write_columns(cols, tmp_path / "log.csv")
    return load_residual_log(
        import_residual_logs([log], tmp_path / "out", load_mapping(robot_mapping(tmp_path, **residual)))
    )


def test_the_path_ahead_is_the_desired_column_shifted(tmp_path):
    cols = robot_log()
    log = import_ok(tmp_path, cols, excitation="sines of 1 cm", excitation_amplitude=0.01)
    td, meta = log.transitions, log.meta
    # 30 samples, ahead up to 2 samples later: 28 observations, 27 transitions, 5 episodes of 5 (2 dropped)
    assert meta["n_transitions"] == 25 and meta["n_episodes"] == 5 and meta["row_names"] == ["log"]
    assert meta["extra"]["import"]["runs"][0]["dropped_transitions"] == 2
    assert meta["excitation"]["description"] == "sines of 1 cm" and meta["excitation"]["amplitude_m"] == 0.01
    obs = td.get("observation").to(torch.float64)
    x_des = torch.tensor(np.stack([cols[f"x_des_{a}"] for a in "xyz"], -1))
    k = 7
    assert torch.allclose(obs[k, :3], x_des[k], atol=1e-7)
    assert torch.allclose(obs[k, 3:6], (x_des[k + 1] - x_des[k]) / 0.01, atol=1e-4)  # h = 1
    assert torch.allclose(obs[k, 6:9], (x_des[k + 2] - x_des[k]) / 0.01, atol=1e-4)  # h = 2
    assert torch.allclose(obs[k, 9:12], torch.full((3,), 0.4, dtype=torch.float64), atol=1e-4)  # 4 mm / 1 cm
    off = torch.tensor(np.stack([cols[f"offset_{a}"] for a in "xyz"], -1))
    assert torch.allclose(td.get("action")[k].double(), off[k] / 0.03, atol=1e-6)
    assert torch.allclose(obs[k, 12:], off[k - 1] / 0.03, atol=1e-6) and float(obs[0, 12:].abs().max()) == 0
    assert torch.equal(td.get(("next", "observation"))[:-1], td.get("observation")[1:])  # one run: contiguous
    err = td.get(("next", "error")).double()
    assert torch.allclose(err, torch.full_like(err, 0.004 * 3**0.5), atol=1e-7)
    assert torch.equal(td.get(("next", "tip_error")), td.get(("next", "error")))  # absent: the measured one
    assert td.get(("next", "done")).reshape(5, 5)[:, -1].all() and td.get(("next", "done")).sum() == 5
    assert torch.equal(td.get("sample_index"), torch.arange(25) % 5) and torch.equal(
        td.get("episode_id"), torch.arange(25) // 5
    )


def test_the_offset_may_come_from_the_set_point(tmp_path):
    cols = robot_log()
    for axis in "xyz":
        cols[f"x_set_{axis}"] = cols[f"x_des_{axis}"] + cols.pop(f"offset_{axis}")
    log = import_ok(tmp_path, cols)
    assert log.meta["n_transitions"] == 25 and float(log.transitions.get("action").abs().max()) > 0.2


def refused(capsys, tmp_path, cols, *extra, **residual) -> str:
    log = write_columns(cols, tmp_path / "log.csv")
    argv = [
        str(log),
        "--residual",
        "--out",
        str(tmp_path / "out"),
        "--mapping",
        str(robot_mapping(tmp_path, **residual)),
    ]
    with pytest.raises(SystemExit) as exc:
        main([*argv, *extra])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert not (tmp_path / "out").exists()
    return err


def test_an_offset_beyond_the_bound_is_refused(tmp_path, capsys):
    cols = robot_log()
    cols["offset_y"][12] = 0.05
    err = refused(capsys, tmp_path, cols)
    assert "row 12, column offset_y" in err and "residual.offset_bound" in err


def test_a_nan_offset_is_refused(tmp_path, capsys):
    cols = robot_log()
    cols["offset_z"][4] = np.nan
    assert "row 4, column offset_z" in refused(capsys, tmp_path, cols)


def test_a_run_changing_its_row_is_refused(tmp_path, capsys):
    cols = robot_log()
    cols["trajectory"] = np.array(["a"] * 20 + ["b"] * 10, dtype=object)
    err = refused(capsys, tmp_path, cols)
    assert "row 20, column trajectory" in err


def test_a_run_too_short_for_an_episode_is_refused(tmp_path, capsys):
    err = refused(capsys, tmp_path, robot_log(n=7))
    assert "7 samples give 4 transitions" in err and "residual.samples_per_episode" in err


def test_a_log_without_offsets_is_refused(tmp_path, capsys):
    cols = {k: v for k, v in robot_log().items() if not k.startswith("offset")}
    err = refused(capsys, tmp_path, cols)
    assert "residual.offset" in err and "columns.x_set" in err


def test_a_path_ahead_beyond_reach_is_refused(tmp_path, capsys):
    cols = robot_log()
    for h in (1, 2):
        for axis in "xyz":
            cols[f"ahead_{h}_{axis}"] = cols[f"x_des_{axis}"].copy()
    cols["ahead_2_x"][9] = 3.0
    assert "row 9, column ahead_2_x" in refused(capsys, tmp_path, cols)


def test_the_mapping_and_options_are_checked(tmp_path, capsys):
    err = refused(capsys, tmp_path, robot_log(), excitation_amplitude=0.05)
    assert "residual.excitation_amplitude" in err and "offset_bound" in err
    assert "--segment" in refused(capsys, tmp_path, robot_log(), "--segment", "10")
    assert "--database" in refused(capsys, tmp_path, robot_log(), "--database", str(tmp_path))


def test_the_command_line_refuses_without_torch(tmp_path):
    cols = robot_log()
    cols["offset_x"][3] = 0.2
    log = write_columns(cols, tmp_path / "log.csv")
    code = (
        "import sys, runpy; sys.argv = ['x', {!r}, '--residual', '--out', {!r}, '--mapping', {!r}]\n"
        "try:\n    runpy.run_module('snake_rl.data.import', run_name='__main__')\n"
        "except SystemExit as e:\n    print('torch' in sys.modules, file=sys.stdout); raise\n"
    ).format(str(log), str(tmp_path / "out"), str(robot_mapping(tmp_path)))
    root = Path(__file__).resolve().parents[1]
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=root)
    assert p.returncode == 2 and p.stdout.strip() == "False", p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and "row 3, column offset_x" in p.stderr
