"""A disk that fills up during training: one line naming the file that could not be written, exit
status 2, the last checkpoint intact, and ``resume=true`` finishes the run once there is space.

Always run: a write that fails with ``ENOSPC`` (monkeypatched) in the checkpoint writer and in the
metrics writer. Where the test can mount a small tmpfs (root on Linux), also a real full filesystem;
skipped cleanly elsewhere."""

from __future__ import annotations

import builtins
import errno
import functools
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import snake_rl.training.checkpoint as ckpt
import snake_rl.training.logging as run_logging
from snake_rl.train import main as train_main
from snake_rl.training.disk import DiskFullError, disk_full_cause, disk_full_error
from snake_rl.training.logging import read_csv
from tests.cli import run_tool

run_train = functools.partial(run_tool, "snake_rl.train", train_main)

EPISODES = 10
OVERRIDES = [
    "seed=5",
    f"train.episodes={EPISODES}",
    "train.num_envs=2",
    "env.max_steps=8",
    "train.checkpoint_every=4",
    "train.updates_per_batch=4",
    "train.warmup_frames=8",
    "agent.batch_size=8",
    "buffer.capacity=512",  # last.pt about 0.95 MB (the buffer), best.pt about 0.47 MB
    "train.eval_at=[0,4,8]",
    "train.eval_envs=2",
    "train.progress=false",
    "train.plots=false",
    "logger.summary=false",
]


def enospc() -> OSError:
    return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def check_one_line(result, names) -> None:
    assert result.returncode == 2, result.stderr[-2000:]
    assert "Traceback" not in result.stderr and "HYDRA_FULL_ERROR" not in result.stderr, result.stderr[-2000:]
    lines = [line for line in result.stderr.strip().splitlines() if line.strip()]
    assert len(lines) == 1, result.stderr
    for name in names:
        assert name in lines[0], (name, lines[0])


def check_resumable(run: Path, capfd, expect_checkpoint_episode: int) -> None:
    """The checkpoint left behind loads, no temporary file is left, and resume finishes the run."""
    assert ckpt.load(str(run / "checkpoints" / "last.pt"), "last")["loop"]["episodes"] == expect_checkpoint_episode
    assert not [p for p in run.rglob("*.tmp*")], list(run.rglob("*.tmp*"))
    out = run_train([*OVERRIDES, "resume=true", f"hydra.run.dir={run}"], run.parent, capfd)
    assert out.returncode == 0, out.stderr[-2000:]
    assert [int(r["episode"]) for r in read_csv(run / "metrics.csv")] == list(range(1, EPISODES + 1))
    assert ckpt.load(str(run / "checkpoints" / "last.pt"), "last")["loop"]["episodes"] == EPISODES


def test_disk_full_cause_follows_the_chain():
    try:
        try:
            raise enospc()
        except OSError:
            raise RuntimeError("[enforce fail at inline_container.cc] unexpected pos")  # noqa: B904 (as torch.save)
    except RuntimeError as exc:
        assert disk_full_cause(exc).errno == errno.ENOSPC
        err = disk_full_error(exc, "/nowhere/run")
    assert isinstance(err, DiskFullError) and "/nowhere/run" in str(err) and "start the run again" in str(err)
    assert disk_full_cause(OSError(errno.EACCES, "Permission denied")) is None
    assert disk_full_error(ValueError("not a disk"), "/nowhere/run") is None


def test_a_full_disk_while_checkpointing_is_one_line_and_resume_finishes(tmp_path, capfd, monkeypatch):
    real_save = torch.save
    saves = {"last.pt": 0}

    def save(obj, fh, *args, **kwargs):  # the second last.pt finds the disk full, as torch.save reports it
        if "last.pt.tmp" in str(getattr(fh, "name", "")):  # save_atomic's temporary file of last.pt
            saves["last.pt"] += 1
            if saves["last.pt"] == 2:
                fh.write(b"PK\x03\x04 partial")
                try:
                    raise enospc()
                except OSError:
                    raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 704 vs 598")  # noqa: B904
        return real_save(obj, fh, *args, **kwargs)

    monkeypatch.setattr(ckpt.torch, "save", save)
    run = tmp_path / "run"
    out = run_train([*OVERRIDES, f"hydra.run.dir={run}"], tmp_path, capfd)
    check_one_line(out, [str(run / "checkpoints" / "last.pt"), "no space left", "resume=true"])
    monkeypatch.setattr(ckpt.torch, "save", real_save)
    check_resumable(run, capfd, expect_checkpoint_episode=4)


def test_a_full_disk_while_logging_metrics_is_one_line_and_resume_finishes(tmp_path, capfd, monkeypatch):
    real_open = builtins.open

    class FillingFile:
        """metrics.csv on a disk that fills up after 6 rows: the 7th flush writes half a row, then fails."""

        def __init__(self, fh):
            self._fh, self._flushes = fh, 0

        def write(self, text):
            return self._fh.write(text)

        def flush(self):
            self._flushes += 1
            if self._flushes > 7:  # the header, then 6 rows
                self._fh.flush()
                raise enospc()  # a buffered flush names no file
            self._fh.flush()

        def __getattr__(self, name):
            return getattr(self._fh, name)

    def filling_open(path, mode="r", *args, **kwargs):
        fh = real_open(path, mode, *args, **kwargs)
        return FillingFile(fh) if str(path).endswith("metrics.csv") and mode in ("a", "w") else fh

    monkeypatch.setattr(run_logging, "open", filling_open, raising=False)
    run = tmp_path / "run"
    out = run_train([*OVERRIDES, f"hydra.run.dir={run}"], tmp_path, capfd)
    check_one_line(out, [str(run / "metrics.csv"), "no space left", "resume=true"])
    monkeypatch.delattr(run_logging, "open")
    check_resumable(run, capfd, expect_checkpoint_episode=4)


def _mount_tmpfs(where: Path, size: str) -> None:
    if sys.platform != "linux" or os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root on Linux")
    where.mkdir()
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)], capture_output=True)
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.decode(errors='replace').strip()}")


def test_a_filesystem_that_fills_up(tmp_path, capfd):
    """On a 2 MB tmpfs the first last.pt (about 0.95 MB) and best.pt (about 0.47 MB) fit, the second
    last.pt (its temporary file beside the old one) does not."""
    disk = tmp_path / "disk"
    _mount_tmpfs(disk, "2M")
    try:
        run = disk / "run"
        out = run_tool("snake_rl.train", train_main, [*OVERRIDES, f"hydra.run.dir={run}"], tmp_path)  # a process
        check_one_line(out, [str(run), "no space left", "resume=true"])
        subprocess.run(["mount", "-o", "remount,size=16M", str(disk)], check=True)  # space again
        check_resumable(run, capfd, expect_checkpoint_episode=4)
    finally:
        subprocess.run(["umount", "-l", str(disk)], capture_output=True)
