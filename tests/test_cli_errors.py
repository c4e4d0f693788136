"""Every command-line tool fails cleanly and loses nothing: a bad config, file or state gives one or two
lines naming the field or file and exit status 2, no traceback, and every file that existed before is
byte-identical after (docs/errors.md has the table).

The Hydra tools (training, database build) run as a process for one case of each kind of refusal
(``TRAIN_PROCESS_CASES``, ``COMPOSITION_PROCESS_CASES``, ``BUILD_PROCESS_CASES``, the killed build) and
inside this process for the others (``tests/cli.py``: the same code path without the process's imports);
the argparse tools' ``main(argv)`` is called directly."""

import functools
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from snake_rl.config import compose
from snake_rl.data.build import main as build_main
from snake_rl.train import main as train_main
from snake_rl.training import train
from tests.cli import run_tool
from tests.dataset_db import write_synthetic_database
from tests.tiny import TINY_BUILD

REPO = Path(__file__).resolve().parents[1]
TINY = [
    "env.max_steps=5",
    "train.episodes=2",
    "train.num_envs=2",
    "train.updates_per_batch=2",
    "train.warmup_frames=4",
    "agent.batch_size=4",
    "train.eval_at=[]",
    "train.progress=false",
    "train.plots=false",
    "train.eval_envs=2",
    "train.checkpoint_every=0",
]


def snapshot(*roots) -> dict:
    """``{path: bytes}`` of every file below ``roots``."""
    out = {}
    for root in roots:
        root = Path(root)
        files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file()) if root.exists() else []
        out.update({str(p): p.read_bytes() for p in files})
    return out


def check_refused(result, stderr: str, names: list[str], before: dict, roots, hydra: bool = False) -> None:
    """Exit status 2 and one to three lines (``hydra``: Hydra's own composition error, status 1 and its
    list of the allowed options), naming ``names``, no traceback, ``roots`` unchanged."""
    assert result == (1 if hydra else 2), f"exit status {result}, stderr: {stderr[-1500:]}"
    assert "Traceback" not in stderr, stderr[-1500:]
    lines = [line for line in stderr.strip().splitlines() if line.strip() and "Warning" not in line]
    assert 1 <= len(lines) <= (12 if hydra else 3), stderr
    for name in names:
        assert name in stderr, f"{name!r} not in {stderr!r}"
    assert snapshot(*roots) == before, "a file that existed before was changed"


#: ``run_train(args, cwd, capfd=None)``: the training CLI, in this process when ``capfd`` is given.
run_train = functools.partial(run_tool, "snake_rl.train", train_main)


@pytest.fixture(scope="module")
def arm_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("arm") / "run"
    train(compose(["+experiment=model_based", *TINY]), str(run))
    return run


@pytest.fixture(scope="module")
def db(tmp_path_factory):
    return write_synthetic_database(tmp_path_factory.mktemp("db") / "db", n_traj=3, n_samples=21)


# ----------------------------------------------------------------------------- training
TRAIN_CASES = {
    "range": (["train.episodes=0"], ["train.episodes"]),
    "appended unknown key": (["+train.nonsense=1"], ["train.nonsense"]),
    "env option": (["env.n_links=0"], ["env.n_links"]),
    "joints": (["env.joints=heavy"], ["env.joints"]),
    "device": (["device=cuda:7"], ["device"]),
}
DATA_TINY = TINY[1:]  # the data-driven env has no max_steps


def test_train_refuses_a_missing_database(tmp_path, capfd):
    out = run_train(
        ["+experiment=data_driven", "env.database=/nonexistent/db", *DATA_TINY, f"hydra.run.dir={tmp_path / 'run'}"],
        tmp_path,
        capfd,
    )
    check_refused(out.returncode, out.stderr, ["env.database", "/nonexistent/db", "does not exist"], {}, [])


#: The cases run as a process, as a user runs them (the others run inside the test's process).
TRAIN_PROCESS_CASES = ("range",)


@pytest.mark.parametrize("case", sorted(TRAIN_CASES))
def test_train_refuses_bad_configs(case, tmp_path, capfd):
    overrides, names = TRAIN_CASES[case]
    in_process = None if case in TRAIN_PROCESS_CASES else capfd
    out = run_train([*TINY, *overrides, f"hydra.run.dir={tmp_path / 'run'}"], tmp_path, in_process)
    check_refused(out.returncode, out.stderr, names, {}, [])
    assert not (tmp_path / "run" / "metrics.csv").exists()


def test_train_refuses_a_file_as_database_and_an_episode_longer_than_the_data(tmp_path, db, capfd):
    f = tmp_path / "file.txt"
    f.write_text("not a database")
    before = snapshot(f, db)
    out = run_train(
        ["+experiment=data_driven", f"env.database={f}", *DATA_TINY, f"hydra.run.dir={tmp_path / 'r1'}"],
        tmp_path,
        capfd,
    )
    check_refused(out.returncode, out.stderr, ["env.database", str(f), "is a file"], before, [f, db])
    out = run_train(
        [
            "+experiment=data_driven",
            f"env.database={db}",
            "env.samples_per_episode=50",
            *DATA_TINY,
            f"hydra.run.dir={tmp_path / 'r2'}",
        ],
        tmp_path,
        capfd,
    )
    check_refused(out.returncode, out.stderr, ["env.samples_per_episode", "[1, 20]"], before, [f, db])


def test_train_refuses_a_broken_database(tmp_path, db, capfd):
    broken = tmp_path / "broken"
    broken.mkdir()
    for p in Path(db).rglob("*"):
        if p.is_file():
            (broken / p.relative_to(db)).parent.mkdir(parents=True, exist_ok=True)
            (broken / p.relative_to(db)).write_bytes(p.read_bytes())
    array = sorted((broken / "arrays").rglob("*.memmap"))[0]
    array.write_bytes(array.read_bytes()[: len(array.read_bytes()) // 2])  # truncated
    before = snapshot(broken)
    out = run_train(
        ["+experiment=data_driven", f"env.database={broken}", *DATA_TINY, f"hydra.run.dir={tmp_path / 'r'}"],
        tmp_path,
        capfd,
    )
    check_refused(out.returncode, out.stderr, [str(broken)], before, [broken])
    (broken / "database.json").write_text("{ not json")
    before = snapshot(broken)
    out = run_train(
        ["+experiment=data_driven", f"env.database={broken}", *DATA_TINY, f"hydra.run.dir={tmp_path / 'r'}"],
        tmp_path,
        capfd,
    )
    check_refused(out.returncode, out.stderr, ["database.json"], before, [broken])


def test_resume_without_checkpoint_refuses_and_keeps_the_run(tmp_path, capfd):
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.csv").write_text("episode\n1\n")
    (run / "summary.json").write_text("{}")
    before = snapshot(run)
    out = run_train([*TINY, f"hydra.run.dir={run}", "resume=true"], tmp_path, capfd)
    check_refused(
        out.returncode, out.stderr, ["resume=true", "last.pt"], before, [run / "metrics.csv", run / "summary.json"]
    )


def test_a_new_run_never_overwrites_an_old_one(tmp_path, arm_run, capfd):
    before = snapshot(arm_run / "metrics.csv", arm_run / "checkpoints")
    out = run_train(["+experiment=model_based", *TINY, f"hydra.run.dir={arm_run}"], tmp_path, capfd)
    check_refused(
        out.returncode,
        out.stderr,
        [str(arm_run), "resume=true"],
        before,
        [arm_run / "metrics.csv", arm_run / "checkpoints"],
    )


@pytest.mark.parametrize("damage", ["truncated", "random bytes"])
def test_resume_from_a_damaged_checkpoint_refuses(tmp_path, arm_run, damage, capfd):
    run = tmp_path / "run"
    subprocess.run(["cp", "-r", str(arm_run), str(run)], check=True)
    last = run / "checkpoints" / "last.pt"
    data = last.read_bytes()
    last.write_bytes(data[: len(data) // 3] if damage == "truncated" else os.urandom(4096))
    results = [run / "metrics.csv", run / "summary.json", run / "checkpoints"]  # (Hydra rewrites .hydra/ itself)
    before = snapshot(*results)
    out = run_train(["+experiment=model_based", *TINY, f"hydra.run.dir={run}", "resume=true"], tmp_path, capfd)
    check_refused(out.returncode, out.stderr, [str(last)], before, results)


# ----------------------------------------------------------------------------- argparse tools
def call(main, argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    return exc.value.code, capsys.readouterr().err


def test_evaluation_refuses_missing_run_and_checkpoints(tmp_path, capsys, arm_run):
    from snake_rl.cli.evaluate import main

    code, err = call(main, [str(tmp_path / "nope")], capsys)
    check_refused(code, err, [str(tmp_path / "nope")], {}, [])
    empty = tmp_path / "empty"
    empty.mkdir()
    code, err = call(main, [str(empty)], capsys)
    check_refused(code, err, ["last.pt", "no last checkpoint"], {}, [])
    before = snapshot(arm_run)
    code, err = call(main, [str(arm_run), "--starts", "0", "--conditions", "nominal"], capsys)
    check_refused(code, err, ["--starts"], before, [arm_run])


def test_evaluation_refuses_a_corrupted_checkpoint(tmp_path, capsys, arm_run):
    from snake_rl.cli.evaluate import main

    run = tmp_path / "run"
    subprocess.run(["cp", "-r", str(arm_run), str(run)], check=True)
    last = run / "checkpoints" / "last.pt"
    last.write_bytes(last.read_bytes()[:1000])
    before = snapshot(run)
    code, err = call(main, [str(run)], capsys)
    check_refused(code, err, [str(last)], before, [run])


def test_evaluation_debug_flag_shows_the_traceback(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "snake_rl.evaluation", str(tmp_path / "nope"), "--debug"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode != 0 and "Traceback" in out.stderr


def test_data_driven_evaluation_refuses_bad_rows(tmp_path, capsys, db):
    from snake_rl.cli.evaluate import main

    run = tmp_path / "run"
    train(compose(["+experiment=data_driven", f"env.database={db}", "env.samples_per_episode=3", *DATA_TINY]), str(run))
    before = snapshot(run)
    code, err = call(main, [str(run), "--rows", "first,second"], capsys)
    check_refused(code, err, ["--rows"], before, [run])


def test_report_refuses_a_missing_path(tmp_path, capsys):
    from snake_rl.report import main

    code, err = call(main, [str(tmp_path / "nope")], capsys)
    check_refused(code, err, [str(tmp_path / "nope")], {}, [])


def test_database_report_refuses_missing_and_broken_databases(tmp_path, capsys, db):
    from snake_rl.data.report import main

    code, err = call(main, [str(tmp_path / "nope")], capsys)
    check_refused(code, err, [str(tmp_path / "nope")], {}, [])
    not_db = tmp_path / "dir"
    not_db.mkdir()
    code, err = call(main, [str(not_db)], capsys)
    check_refused(code, err, ["database.json"], {}, [])
    broken = tmp_path / "broken"
    subprocess.run(["cp", "-r", str(db), str(broken)], check=True)
    (broken / "database.json").write_text("[]")
    before = snapshot(broken)
    code, err = call(main, [str(broken)], capsys)
    check_refused(code, err, [str(broken)], before, [broken])
    assert torch.__version__  # the module imports torch: the in-process call ran the real tool


# ----------------------------------------------------------------------------- database build
BUILD_SMALL = [*TINY_BUILD, "duration=6", "sample_dt=1.0", "samples_per_episode=3"]


#: The database build's CLI, likewise.
run_build = functools.partial(run_tool, "snake_rl.data.build", build_main)


BUILD_CASES = {
    "n_trajectories": (["n_trajectories=-1"], ["n_trajectories"]),
    "controller": (["controller=lqr"], ["controller"]),
    "sample_dt": (["sample_dt=0.013"], ["sample_dt"]),
}


COMPOSITION_CASES = {
    "unknown group option": (run_build, ["plant=unobtainium"], ["plant/unobtainium"]),
    "unknown key": (run_train, ["env.nonsense=1"], ["env.nonsense"]),
    "wrong type": (run_train, ["train.episodes=many"], ["train.episodes", "many"]),
    "unknown experiment": (run_train, ["+experiment=nope"], ["experiment/nope"]),
}


#: Run as a process (the others inside the test's process).
COMPOSITION_PROCESS_CASES = ("unknown key",)


@pytest.mark.parametrize("case", sorted(COMPOSITION_CASES))
def test_composition_errors_are_one_line_and_exit_2(case, tmp_path, capfd):
    runner, overrides, names = COMPOSITION_CASES[case]
    base = [f"out={tmp_path / 'db'}", *BUILD_SMALL] if runner is run_build else TINY
    in_process = None if case in COMPOSITION_PROCESS_CASES else capfd
    out = runner([*base, *overrides, f"hydra.run.dir={tmp_path / 'h'}"], tmp_path, in_process)
    check_refused(out.returncode, out.stderr, names, {}, [])


def test_sweeps_and_hydra_flags_are_left_to_hydra(tmp_path, capfd):
    out = run_train(["-m", *TINY, "env.nonsense=1", "seed=0,1", f"hydra.sweep.dir={tmp_path / 's'}"], tmp_path, capfd)
    check_refused(out.returncode, out.stderr, ["env.nonsense"], {}, [], hydra=True)


#: Run as a process (the others inside the test's process).
BUILD_PROCESS_CASES = ("n_trajectories",)


@pytest.mark.parametrize("case", sorted(BUILD_CASES))
def test_build_refuses_bad_configs(case, tmp_path, capfd):
    overrides, names = BUILD_CASES[case]
    in_process = None if case in BUILD_PROCESS_CASES else capfd
    out = run_build(
        [f"out={tmp_path / 'db'}", *BUILD_SMALL, *overrides, f"hydra.run.dir={tmp_path / 'h'}"], tmp_path, in_process
    )
    check_refused(out.returncode, out.stderr, names, {}, [])
    assert not (tmp_path / "db").exists()


def test_build_refuses_an_existing_out(tmp_path, db, capfd):
    before = snapshot(db)
    out = run_build([f"out={db}", *BUILD_SMALL, "n_trajectories=0", f"hydra.run.dir={tmp_path / 'h'}"], tmp_path, capfd)
    check_refused(out.returncode, out.stderr, [str(db), "overwrite=true"], before, [db])


def _not_a_database(tmp_path, kind: str) -> Path:
    """A non-empty directory without ``database.json``, or a plain file."""
    if kind == "file":
        out = tmp_path / "notes.txt"
        out.write_text("not a database")
        return out
    out = tmp_path / "results"
    out.mkdir()
    (out / "keep.txt").write_text("someone's results")
    return out


@pytest.mark.parametrize("kind", ["directory", "file"])
def test_build_refuses_to_overwrite_what_is_not_a_database(kind, tmp_path, capfd):
    out_dir = _not_a_database(tmp_path, kind)
    before = snapshot(out_dir)
    out = run_build(
        [f"out={out_dir}", "overwrite=true", *BUILD_SMALL, "n_trajectories=0", f"hydra.run.dir={tmp_path / 'h'}"],
        tmp_path,
        capfd,
    )
    check_refused(out.returncode, out.stderr, [str(out_dir), "not a"], before, [out_dir])


def test_build_refused_at_write_time_is_one_line_too(tmp_path, capfd, monkeypatch):
    """``out`` turns into a non-database while the build simulates (here: as the early check passes):
    the writer's own refusal, a ``FileExistsError``, is reported the same way."""
    import snake_rl.data.builder as builder_mod  # build_database's early check

    appeared = tmp_path / "results"
    monkeypatch.setattr(builder_mod, "check_out", lambda out, overwrite: _not_a_database(tmp_path, "directory"))
    out = run_build(
        [f"out={appeared}", "overwrite=true", *BUILD_SMALL, "n_trajectories=0", f"hydra.run.dir={tmp_path / 'h'}"],
        tmp_path,
        capfd,
    )
    expected = {str(appeared / "keep.txt"): b"someone's results"}
    check_refused(out.returncode, out.stderr, [str(appeared), "not a database"], expected, [appeared])


@pytest.mark.slow
def test_a_killed_build_leaves_no_database_and_a_rerun_completes_it(tmp_path):
    from snake_rl.data import load_database
    from snake_rl.data.storage import is_database_dir

    out = tmp_path / "db"
    cmd = [
        sys.executable,
        "-m",
        "snake_rl.data.build",
        f"out={out}",
        *BUILD_SMALL,
        "n_trajectories=1",
        f"hydra.run.dir={tmp_path / 'h'}",
    ]
    for delay in (0.5, 2.0, 4.0):  # during start-up, simulation and writing
        proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            proc.wait(timeout=delay)
        except subprocess.TimeoutExpired:
            proc.kill()  # SIGKILL
            proc.wait()
        if out.exists():  # finished before the kill: it must be complete
            load_database(out, verify_checksums=True)
            break
    done = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    if is_database_dir(out) and done.returncode == 2:  # an earlier run finished: out exists, refused
        assert "already exists" in done.stderr
    else:
        assert done.returncode == 0, done.stderr[-1500:]
    load_database(out, verify_checksums=True)
    assert not list(tmp_path.glob(".db.tmp-*"))  # the killed builds' temporaries are gone
