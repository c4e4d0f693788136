"""Closed-loop evaluation of a trained run: ``python -m snake_rl.evaluation RUN_DIR [options]``.

Loads the run's actor (``checkpoints/last.pt``, or ``best.pt`` with ``--checkpoint best``) and runs
its task's closed-loop evaluation (:meth:`snake_rl.tasks.base.Task.evaluate_closed_loop`): for a
model-based run the torque controller under plant mismatch, an untrained disturbance and wider
starts beside PD + gravity and computed torque; for a data-driven run the corrector as the
controller's set-point on held-out trajectories under model mismatch. Writes ``RUN_DIR/closed_loop.md``
(a Markdown table) and ``closed_loop.json`` (or ``--out FILE`` and the JSON beside it).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Optional, Sequence

import snake_rl.training as training
from snake_rl import atomic
from snake_rl.cli.runs import CHECKPOINTS, load_actor, load_run
from snake_rl.errors import cli
from snake_rl.tasks.spec import TASK_SPECS

__all__ = ["main", "load_actor"]


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m snake_rl.evaluation", description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir", type=Path)
    p.add_argument(
        "--conditions",
        default="all",
        choices=["all", "nominal"],
        help="all plant conditions, or only the nominal plant",
    )
    p.add_argument(
        "--checkpoint",
        default="last",
        choices=list(CHECKPOINTS),
        help="the actor of checkpoints/last.pt (default) or of best.pt (train.keep_best)",
    )
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--debug", action="store_true", help="show the traceback of an expected error")
    p.add_argument(
        "--out", type=Path, default=None, help="Markdown file (default RUN_DIR/closed_loop.md; the JSON beside it)"
    )
    for spec in TASK_SPECS.values():  # the tasks' options from their torch-free specs: --help imports no torch
        spec.add_evaluation_arguments(p.add_argument_group(f"{spec.name} runs"))
    return p


@cli("snake_rl.evaluation")
def main(argv: Optional[Sequence[str]] = None) -> Path:
    args = parser().parse_args(argv)
    training.threads.set_threads(args.threads)
    run = load_run(args.run_dir, args.checkpoint)
    text, rows = run.task.evaluate_closed_loop(run.actor, run.cfg, run.env, args)
    out = args.out or args.run_dir / "closed_loop.md"
    atomic.write_text(out.with_suffix(".json"), json.dumps(rows, indent=2))
    atomic.write_text(out, text)
    print(text)
    return out
