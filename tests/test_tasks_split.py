"""One task per mode: dataset tracking and closed-loop tracking are two tasks of TASKS, each with its
own schema; neither module tests the other's mode; old run configs saved with ``env.corrector.mode``
load as their task's; the tasks' evaluation options are dataclasses that cli/evaluate.py turns into flags."""

import ast
import dataclasses
from pathlib import Path

import pytest

from snake_rl.config import compose, validate
from snake_rl.errors import UserError
from snake_rl.tasks.spec import (
    TASK_SPECS,
    ClosedLoopTrackingEnvConfig,
    ClosedLoopTrackingEvaluationOptions,
    DatasetTrackingEnvConfig,
    TrackingEvaluationOptions,
    upgrade_config,
)

PKG = Path(__file__).resolve().parents[1] / "snake_rl"

#: An env config as runs of the online corrector saved it (env.kind dataset_tracking, corrector.mode online).
OLD_ONLINE_ENV = {
    "kind": "dataset_tracking",
    "database": "/some/db",
    "build_n_trajectories": 8,
    "build_overrides": {"plant": "realistic"},
    "samples_per_episode": 100,
    "start": "random",
    "train_trajectories": None,
    "heldout_trajectories": [-2, -1],
    "workspace": "data",
    "workspace_margin": 0.05,
    "eval_rows_plot": 1,
    "dtype": "float32",
    "corrector": {
        "mode": "online",
        "input": "paper",
        "action": "position",
        "offset_bound": 0.03,
        "velocity_scale": 10.0,
        "target": "x_set",
        "online": {
            "sample_dt": 0.1,
            "lookahead": [1, 5, 10],
            "feature_scale": 0.01,
            "action": "increment",
            "increment_bound": 0.002,
            "reward": "x_meas",
            "start": "zero",
            "trajectories": "generated",
            "n_trajectories": 32,
            "trajectory_seed": 1,
            "eval_envs": 16,
        },
    },
}


def test_tasks_lists_the_three_tasks_each_an_instance_of_its_spec():
    from snake_rl.tasks import TASKS

    assert list(TASKS) == ["snake_arm", "dataset_tracking", "closed_loop_tracking"]
    assert list(TASK_SPECS) == list(TASKS)
    for kind, task in TASKS.items():
        assert isinstance(task, type(TASK_SPECS[kind])) and task.name == kind
    assert TASK_SPECS["closed_loop_tracking"].schema is ClosedLoopTrackingEnvConfig
    assert TASK_SPECS["dataset_tracking"].schema is DatasetTrackingEnvConfig


def test_the_online_experiment_composes_to_closed_loop_tracking():
    cfg = compose(["+experiment=closed_loop_online"])
    validate(cfg)
    assert cfg.env.kind == "closed_loop_tracking"
    assert (cfg.env.offset_bound, cfg.env.action, cfg.env.eval_envs, cfg.env.samples_per_episode) == (
        0.03,
        "offset",
        16,
        100,
    )
    assert "corrector" not in cfg.env
    assert compose(["+experiment=data_driven"]).env.kind == "dataset_tracking"


def test_the_dataset_tracking_schema_has_no_mode():
    names = {f.name for f in dataclasses.fields(DatasetTrackingEnvConfig)}
    corrector = {f.name for f in dataclasses.fields(DatasetTrackingEnvConfig().corrector)}
    assert "mode" not in corrector and "online" not in corrector and "corrector" in names
    with pytest.raises(Exception, match="mode"):
        compose(["+experiment=data_driven", "env.corrector.mode=online"])


def test_an_old_online_config_loads_as_closed_loop_tracking():
    new = upgrade_config({"seed": 3, "env": OLD_ONLINE_ENV})
    env = new["env"]
    assert new["seed"] == 3 and env["kind"] == "closed_loop_tracking"
    assert env["offset_bound"] == 0.03 and env["action"] == "increment" and env["start"] == "zero"
    assert env["database"] == "/some/db" and env["eval_envs"] == 16 and "corrector" not in env
    assert set(env) <= {f.name for f in dataclasses.fields(ClosedLoopTrackingEnvConfig)}
    # it passes today's schema and checks
    from omegaconf import OmegaConf

    merged = OmegaConf.merge(OmegaConf.structured(ClosedLoopTrackingEnvConfig), env)
    TASK_SPECS["closed_loop_tracking"].validate(merged)
    assert upgrade_config(new) == new  # idempotent
    assert OLD_ONLINE_ENV["corrector"]["mode"] == "online"  # the input is not changed


def test_an_old_offline_config_loses_the_mode_fields():
    old = {**OLD_ONLINE_ENV, "corrector": {**OLD_ONLINE_ENV["corrector"], "mode": "offline"}}
    env = upgrade_config({"env": old})["env"]
    assert env["kind"] == "dataset_tracking" and env["start"] == "random"
    assert env["corrector"] == {
        "input": "paper",
        "action": "position",
        "offset_bound": 0.03,
        "velocity_scale": 10.0,
        "target": "x_set",
    }
    arm = {"env": {"kind": "snake_arm", "n_links": 2}}
    assert upgrade_config(arm) == arm


def _source(module: str) -> str:
    return (PKG / "tasks" / f"{module}.py").read_text()


def _imported(module: str) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(_source(module))):
        if isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return out


def test_neither_task_module_references_the_other_mode():
    offline, residual = _source("dataset_tracking"), _source("closed_loop_tracking")
    assert "snake_rl.tasks.closed_loop_tracking" not in _imported("dataset_tracking")
    assert "snake_rl.tasks.dataset_tracking" not in _imported("closed_loop_tracking")
    for word in ("is_online", "corrector.mode", ".online", "online_", "closed_loop_tracking", "ClosedLoopTracking"):
        assert word not in offline, word
    for word in ("is_online", "corrector.mode", "corrector_config", "DatasetTracking", "workspace"):
        assert word not in residual, word
    for path in PKG.rglob("*.py"):
        assert "is_online" not in path.read_text(), path
    assert not (PKG / "tasks" / "closed_loop_online.py").exists()
    assert not (PKG / "tasks" / "dataset_closed_loop.py").exists()
    assert not (PKG / "evaluation" / "closed_loop.py").exists()


def test_tasks_build_no_argparse_options():
    for path in (PKG / "tasks").glob("*.py"):
        assert "argparse" not in path.read_text(), path


def test_evaluation_options_become_flags_and_belong_to_their_task():
    from snake_rl.cli.evaluate import parser, task_options

    p = parser()
    flags = {a.dest: a for a in p._actions}
    for spec in TASK_SPECS.values():
        for f in dataclasses.fields(spec.evaluation_options):
            assert f.name in flags, f.name
    assert flags["conditions"].choices == ("all", "nominal")
    args = p.parse_args(["RUN", "--integrator-ki", "2", "--seeds", "3"])
    opts = task_options("closed_loop_tracking", args)
    assert isinstance(opts, ClosedLoopTrackingEvaluationOptions)
    assert (opts.integrator_ki, opts.seeds, opts.noise_seed, opts.rows) == (2.0, 3, 0, None)
    with pytest.raises(UserError, match="--integrator-ki"):
        task_options("dataset_tracking", args)
    opts = task_options("dataset_tracking", p.parse_args(["RUN", "--trajectories", "x.yaml"]))
    assert type(opts) is TrackingEvaluationOptions and opts.trajectories == Path("x.yaml")
    with pytest.raises(UserError, match="--conditions"):
        task_options("dataset_tracking", p.parse_args(["RUN", "--conditions", "nominal"]))
    assert task_options("snake_arm", p.parse_args(["RUN"])).conditions == "all"


def test_an_old_online_run_resumes_under_the_online_experiment():
    """``check_resume`` compares the checkpoint's config (read through ``upgrade_config``) with the
    composed one: an old online run's config, rewritten into the old layout, shows no change."""
    from snake_rl.config import to_container
    from snake_rl.tasks.spec import DATABASE_FIELDS
    from snake_rl.training.checkpoint import config_changes

    new = to_container(compose(["+experiment=closed_loop_online"]))
    env = dict(new["env"])
    residual = {k: env.pop(k) for k in list(env) if k not in DATABASE_FIELDS and k != "kind"}
    bound = residual.pop("offset_bound")
    old_env = {
        **env,
        "kind": "dataset_tracking",
        "start": "random",
        "workspace": "data",
        "workspace_margin": 0.05,
        "eval_rows_plot": 1,
        "corrector": {"mode": "online", "input": "paper", "offset_bound": bound, "online": residual},
    }
    assert config_changes(upgrade_config({**new, "env": old_env}), new) == []
