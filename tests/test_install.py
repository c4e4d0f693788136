"""The package installs like one: a wheel, installed into a fresh venv, trains from an empty
directory with its own configs (pkg://snake_rl.conf), through the console script."""

import os
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest
import tomllib

REPO = Path(__file__).resolve().parents[1]


def test_pyproject_lists_every_package():
    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(REPO).parts) for p in (REPO / "snake_rl").rglob("__init__.py")}
    assert found | {"snake_rl.conf"} == listed


@pytest.mark.slow
def test_wheel_installs_and_trains_from_an_empty_directory(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(wheels), str(REPO)],
        check=True,
        cwd=tmp_path,
    )
    (wheel,) = wheels.glob("snake_rl-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "snake_rl/conf/config.yaml" in names and "snake_rl/conf/experiment/model_based.yaml" in names
    assert "snake_rl/py.typed" in names
    env = tmp_path / "venv"
    venv.create(env, with_pip=False)
    site = Path(sysconfig.get_path("purelib", vars={"base": str(env), "platbase": str(env)}))
    # the dependencies come from this interpreter's site-packages (appended after the venv's own,
    # so the wheel's snake_rl, not this checkout's editable one, is imported)
    (site / "deps.pth").write_text(sysconfig.get_path("purelib") + "\n")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(env / "bin" / "python"),
            "install",
            "-q",
            "--no-deps",
            str(wheel),
        ],
        check=True,
    )
    work = tmp_path / "empty"
    work.mkdir()
    run_dir = work / "run"
    clean = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    cmd = [
        str(env / "bin" / "snake-rl-train"),
        "train.episodes=2",
        "train.num_envs=2",
        "env.max_steps=5",
        "train.updates_per_batch=2",
        "train.warmup_frames=4",
        "agent.batch_size=4",
        "train.eval_at=[]",
        "train.progress=false",
        "train.plots=false",
        "train.eval_final=false",
        f"hydra.run.dir={run_dir}",
    ]
    out = subprocess.run(cmd, cwd=work, env=clean, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert (run_dir / "metrics.csv").is_file() and (run_dir / "checkpoints" / "last.pt").is_file()
    where = subprocess.run(
        [str(env / "bin" / "python"), "-c", "import snake_rl, snake_rl.conf; print(snake_rl.__file__)"],
        cwd=work,
        env=clean,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert str(env) in where  # the installed wheel ran, not the checkout


def test_a_users_config_dir_adds_to_the_shipped_configs(tmp_path):
    """``--config-dir DIR`` puts the user's configs before the package's (pkg://snake_rl.conf)."""
    (tmp_path / "experiment").mkdir()
    (tmp_path / "experiment" / "mine.yaml").write_text(
        "# @package _global_\ndefaults:\n  - model_based\n  - _self_\nrun_name: mine\ntrain:\n  episodes: 7\n"
    )
    out = subprocess.run(
        [sys.executable, "-m", "snake_rl.train", "--config-dir", str(tmp_path), "+experiment=mine", "--cfg", "job"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert "run_name: mine" in out.stdout and "episodes: 7" in out.stdout and "gamma: 0.95" in out.stdout
