"""A residual corrector learned from the logs of a robot with no model: a simulated residual log
exported as a table, imported twice with no robot model (as the robot's trajectory database and as
its residual log), an offline run trained on them with no simulator anywhere (no monitoring
episodes, no closed-loop evaluation), scored by the offline evaluation; the closed-loop evaluation
refuses it in one line naming the offline one."""

import json

import pytest
import yaml

from snake_rl.config import ConfigError
from snake_rl.data.export import export_residual_table, residual_mapping
from snake_rl.data.importing import has_robot_model, import_logs, load_mapping
from snake_rl.data.loading import read_metadata
from snake_rl.data.residual_import import import_residual_logs
from snake_rl.data.residual_log import load_residual_log
from snake_rl.tasks import TASKS
from tests.test_residual_log import _offline
from tests.test_residual_replay import replay_log, tiny_db  # noqa: F401  (fixtures)

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def robot(replay_log, tmp_path_factory):  # noqa: F811
    """``(database, log)``: the simulated log's table imported with no robot model, as a trajectory
    database (``python -m snake_rl.data.import``) and as a residual log (``--residual``, no ``--database``)."""
    d = tmp_path_factory.mktemp("nomodel")
    table = export_residual_table(replay_log, d / "log.csv")
    (d / "map.yaml").write_text(yaml.safe_dump(residual_mapping(load_residual_log(replay_log))))
    mapping = load_mapping(d / "map.yaml")
    db = import_logs([table], d / "robot_db", mapping)
    log = import_residual_logs([table], d / "robot_log", mapping)
    return db, log


def test_the_imports_have_no_robot_model(robot):
    db, log = robot
    assert not has_robot_model(read_metadata(db))
    assert load_residual_log(log).meta["database_config"]["source"] == "import"
    cfg = _offline(db, log, "agent=mpc")
    task = TASKS["closed_loop_tracking"]
    assert not task.simulated(cfg.env)
    with pytest.raises(ConfigError, match="needs a simulator of the robot"):
        task.make_env(cfg.env, 1)  # the env this run must train without
    obs_dim, action_spec = task.agent_specs(cfg.env)  # from the log, not from an env
    assert obs_dim == load_residual_log(log).meta["observation_dim"] == 15
    assert tuple(action_spec.shape) == (3,) and float(action_spec.space.high.min()) == 1.0


@pytest.mark.parametrize(
    "agent",
    [["agent=mpc"], ["agent=td3bc", "agent.batch_size=8"], ["agent=iql", "agent.batch_size=8"]],
    ids=["mpc", "td3bc", "iql"],
)
def test_an_offline_run_trains_and_is_scored_with_no_simulator(robot, tmp_path, agent, capsys):
    from snake_rl.cli.evaluate import main as closed_loop_main
    from snake_rl.cli.runs import load_run
    from snake_rl.evaluation.offline import main as offline_main
    from snake_rl.training import train

    db, log = robot
    run = tmp_path / "run"
    cfg = _offline(db, log, *agent, "env.heldout_trajectories=[-1]", "logger.summary=true")
    summary = train(cfg, str(run))
    assert summary["updates"] >= 1 and summary["episodes"] == 2
    assert summary["last_eval"] is None and summary.get("baseline") is None  # no closed loop ran
    assert (
        "no simulator" in summary["evaluation"]
        and f"python -m snake_rl.evaluation.offline {run}" in (summary["evaluation"])
    )
    printed = capsys.readouterr().out
    assert (
        f"python -m snake_rl.evaluation.offline {run}" in printed
        and "better" not in printed
        and "eval.csv" not in printed
    )
    assert not (run / "eval.csv").exists() and (run / "checkpoints" / "last.pt").is_file()
    assert load_run(run).env is None
    res = json.loads(offline_main([str(run)]).with_suffix(".json").read_text())
    assert res["robot_model"] is False
    m = res["method"]
    assert m["log"] == str(log) and m["log_rows"] == 4 and m["heldout_rows"] == [3] and m["heldout_transitions"] > 0
    assert m["learner_data"].startswith("the train rows of this log")
    assert 0 <= m["offsets"]["distance_mean_m"] <= m["offsets"]["distance_max_m"] <= 2 * 3**0.5 * 0.03
    with pytest.raises(SystemExit) as exc:  # the closed loop refuses it, naming the offline evaluation
        closed_loop_main([str(run)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "python -m snake_rl.evaluation.offline" in err[0]


def test_online_training_still_needs_the_simulator(robot, tmp_path):
    from snake_rl.training import train

    db, log = robot
    with pytest.raises(ConfigError, match="needs a simulator of the robot"):
        train(_offline(db, log, "agent=td3bc", "train.offline=false"), str(tmp_path / "run"))


def test_a_run_with_no_simulator_resumes(robot, tmp_path):
    """Killed after its checkpoint and resumed: the same networks and metrics as the run uninterrupted
    (no env, so the checkpoint holds no env generator)."""
    import torch

    from snake_rl.training import train

    db, log = robot
    over = ["agent=td3bc", "agent.batch_size=8", "train.checkpoint_every=1", "train.episodes=3"]
    full, killed = tmp_path / "full", tmp_path / "killed"
    train(_offline(db, log, *over), str(full))
    assert train(_offline(db, log, *over, "train.stop_after_episodes=2"), str(killed))["killed"]
    assert train(_offline(db, log, *over, "resume=true"), str(killed))["episodes"] == 3
    a, b = (torch.load(d / "checkpoints" / "last.pt", weights_only=True)["agent"]["loss"] for d in (full, killed))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    rows = [(d / "metrics.csv").read_text().splitlines() for d in (full, killed)]
    q0 = [[r.split(",")[rows[0][0].split(",").index("episode_q0")] for r in rs[1:]] for rs in rows]
    assert len(q0[0]) == 3 and q0[0] == q0[1] and all(v not in ("", "nan") for v in q0[0])
