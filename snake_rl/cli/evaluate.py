"""Closed-loop evaluation of a trained run: ``python -m snake_rl.evaluation RUN_DIR [options]``.

Loads the run's actor (``checkpoints/last.pt``, or ``best.pt`` with ``--checkpoint best``) and runs
its task's closed-loop evaluation (:meth:`snake_rl.tasks.base.Task.evaluate_closed_loop`): for a
model-based run the torque controller under plant mismatch, an untrained disturbance and wider
starts beside PD + gravity and computed torque; for a data-driven run the corrector as the
controller's set-point on held-out trajectories on the run's robot; for a closed-loop tracking run
the residual corrector beside the integrator. Each task declares its options as a dataclass
(:attr:`~snake_rl.tasks.spec.TaskSpec.evaluation_options`); this tool turns their fields into flags. Writes ``RUN_DIR/closed_loop.md``
(a Markdown table) and ``closed_loop.json`` (or ``--out FILE`` and the JSON beside it).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import typing
from pathlib import Path
from typing import Optional, Sequence

import snake_rl.training as training
from snake_rl import atomic
from snake_rl.cli.runs import CHECKPOINTS, load_actor, load_run
from snake_rl.errors import UserError, cli
from snake_rl.tasks.spec import TASK_SPECS

__all__ = ["main", "load_actor", "task_options"]

#: The field types of the tasks' evaluation options that become flags.
FLAG_TYPES = (int, float, str, Path)


def flag(name: str) -> str:
    """``--<name>`` of an option field (``start_seed`` -> ``--start-seed``)."""
    return "--" + name.replace("_", "-")


def _flag_type(cls: type, f: dataclasses.Field) -> type:
    """The argparse type of an option field: its annotation (``Optional[X]``: ``X``) among :data:`FLAG_TYPES`."""
    typ = typing.get_type_hints(cls)[f.name]
    args = [a for a in typing.get_args(typ) if a is not type(None)]
    if typing.get_origin(typ) is typing.Union and len(args) == 1:
        typ = args[0]
    if typ not in FLAG_TYPES:
        raise TypeError(f"{cls.__name__}.{f.name}: an evaluation option must be one of {FLAG_TYPES}, got {typ}")
    return typ


def add_task_options(p: argparse.ArgumentParser) -> None:
    """One flag per field of the tasks' evaluation options (:attr:`~snake_rl.tasks.spec.TaskSpec.evaluation_options`,
    torch-free: ``--help`` imports no task), in one group per set of tasks that declare it. A field
    several tasks declare is one flag (the same type; each task's help when they differ). Flags
    default to absent (:data:`argparse.SUPPRESS`): the run's task fills its own defaults."""
    fields: dict[str, list] = {}  # name -> [(task, cls, field)]
    for spec in TASK_SPECS.values():
        cls = spec.evaluation_options
        for f in dataclasses.fields(cls):
            fields.setdefault(f.name, []).append((spec.name, cls, f))
    groups: dict[tuple, argparse._ArgumentGroup] = {}
    for name, decl in fields.items():
        kinds = tuple(k for k, _, _ in decl)
        types = {_flag_type(cls, f) for _, cls, f in decl}
        if len(types) > 1:
            raise TypeError(f"evaluation option {name}: the tasks {kinds} declare it with different types {types}")
        helps = {}
        for kind, _, f in decl:
            text = f.metadata.get("help", "")
            if f.default is not None:
                text += f" (default {f.default})"
            helps.setdefault(text, []).append(kind)
        text = "; ".join(h if len(helps) == 1 else f"{', '.join(k)}: {h}" for h, k in helps.items())
        choices = decl[0][2].metadata.get("choices")
        if kinds not in groups:
            groups[kinds] = p.add_argument_group(f"{' and '.join(kinds)} runs")
        groups[kinds].add_argument(
            flag(name), dest=name, type=types.pop(), choices=choices, default=argparse.SUPPRESS, help=text
        )


def task_options(kind: str, args: argparse.Namespace):
    """The evaluation options of an ``env.kind`` run from parsed ``args``: an instance of its task's
    :attr:`~snake_rl.tasks.spec.TaskSpec.evaluation_options` (a :class:`UserError` names a given flag
    that its task does not have)."""
    cls = TASK_SPECS[kind].evaluation_options
    own = {f.name for f in dataclasses.fields(cls)}
    every = {f.name for spec in TASK_SPECS.values() for f in dataclasses.fields(spec.evaluation_options)}
    given = {k: v for k, v in vars(args).items() if k in every}
    other = sorted(flag(k) for k in given if k not in own)
    if other:
        raise UserError(
            f"{', '.join(other)} does not apply to an env.kind={kind} run (its options: "
            f"{', '.join(flag(k) for k in sorted(own)) or 'none'})"
        )
    return cls(**given)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m snake_rl.evaluation", description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir", type=Path)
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
    add_task_options(p)
    return p


@cli("snake_rl.evaluation")
def main(argv: Optional[Sequence[str]] = None) -> Path:
    args = parser().parse_args(argv)
    training.threads.set_threads(args.threads)
    run = load_run(args.run_dir, args.checkpoint)
    options = task_options(run.cfg.env.kind, args)
    text, rows = run.task.evaluate_closed_loop(run.actor, run.cfg, run.env, options, args.run_dir, args.checkpoint)
    out = args.out or args.run_dir / "closed_loop.md"
    atomic.write_text(out.with_suffix(".json"), json.dumps(rows, indent=2))
    atomic.write_text(out, text)
    print(text)
    return out
