"""Run a Hydra command-line tool (``python -m snake_rl.train``, ``python -m snake_rl.data.build``) for
the tests of its refusals: as a process (what a user runs) or inside the test's process (its
``main()`` with ``sys.argv`` and the working directory set as ``python -m`` would set them, stdout and
stderr captured at the file descriptors). In a process, a refusal that reaches the data or training
stack (a database, a checkpoint, a build) pays for importing torch, TensorDict and TorchRL, which the
test process has already paid for (a refused config does not import them: docs/benchmarks.md,
"Start-up time of the command-line tools"); the refusal's code path (Hydra's composition, the schema, ``validate``, the entry point's
``UserError`` handling and exit status) is the same either way. Each tool keeps at least one test
that runs it as a process (tests/test_cli_errors.py).
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
from dataclasses import dataclass
from typing import Callable, Sequence

from hydra.core.global_hydra import GlobalHydra


@dataclass
class Result:
    """What a call left: its exit status and its output (as :class:`subprocess.CompletedProcess`)."""

    returncode: int
    stdout: str
    stderr: str


def run_process(module: str, args: Sequence[str], cwd) -> subprocess.CompletedProcess:
    """``python -m module args`` in ``cwd`` (``HYDRA_FULL_ERROR`` unset: the user's default)."""
    return subprocess.run(
        [sys.executable, "-m", module, *args],
        cwd=cwd,
        env={k: v for k, v in os.environ.items() if k != "HYDRA_FULL_ERROR"},
        capture_output=True,
        text=True,
        timeout=300,
    )


def _exit_status(code) -> int:
    """The status ``sys.exit(code)`` gives a process: 0 for None, the int, else 1 (the message printed)."""
    if code is None:
        return 0
    if isinstance(code, int):
        return code
    print(code, file=sys.stderr)
    return 1


def run_in_process(main: Callable[[], None], prog: str, args: Sequence[str], cwd, capfd) -> Result:
    """``main()`` as ``python -m`` runs it: ``sys.argv = [prog, *args]``, working directory ``cwd``,
    ``HYDRA_FULL_ERROR`` unset; the exit status is that of the :class:`SystemExit` it raises (0 if it
    returns). Restores argv, the working directory, the environment, Hydra's global state and the root
    logger's handlers (Hydra configures logging for its run) afterwards."""
    capfd.readouterr()  # drop what the test printed before
    saved_argv, saved_cwd, saved_env = sys.argv, os.getcwd(), os.environ.get("HYDRA_FULL_ERROR")
    root = logging.getLogger()
    saved_handlers, saved_level = root.handlers[:], root.level
    os.environ.pop("HYDRA_FULL_ERROR", None)
    sys.argv = [prog, *args]
    os.chdir(cwd)
    try:
        try:
            main()
            status = 0
        except SystemExit as exit_:
            status = _exit_status(exit_.code)
    finally:
        sys.argv = saved_argv
        os.chdir(saved_cwd)
        if saved_env is not None:
            os.environ["HYDRA_FULL_ERROR"] = saved_env
        GlobalHydra.instance().clear()
        for handler in root.handlers[:]:
            if handler not in saved_handlers:
                root.removeHandler(handler)
                handler.close()
        for handler in saved_handlers:
            if handler not in root.handlers:
                root.addHandler(handler)
        root.setLevel(saved_level)
    out, err = capfd.readouterr()
    return Result(status, out, err)


def run_tool(module: str, main: Callable[[], None], args: Sequence[str], cwd, capfd=None):
    """``python -m module args`` in ``cwd``: ``main()`` inside this process (:func:`run_in_process`)
    when ``capfd`` is given, else as a process (:func:`run_process`)."""
    if capfd is None:
        return run_process(module, args, cwd)
    return run_in_process(main, module, args, cwd, capfd)
