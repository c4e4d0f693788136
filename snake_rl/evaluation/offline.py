"""Offline evaluation of a trained run on its database's logged rows: ``python -m snake_rl.evaluation.offline RUN_DIR``.

For a database without a robot model (imported from a robot's logs, :mod:`snake_rl.data.importing`)
this is the only evaluation there is: no simulator, so no closed loop. It scores, on the run's
held-out rows (``env.heldout_trajectories``) and its train rows:

* the run's learned method by its replay metric (:data:`SCORERS`, by ``env.kind``):
  ``dataset_tracking``: the corrector's data-set error ``|corrector(x_meas) - x_des|`` (the paper's
  Table 2 metric) beside the logged controller's own ``|x_meas - x_des|``;
* the least-squares calibration (fitted on the train rows, scored on the held-out rows) when the
  log has joint readings (:func:`~snake_rl.evaluation.logged.calibration_replay`).

Every report carries :data:`~snake_rl.evaluation.logged.CLOSED_LOOP_NOTE`: a replay is not a
closed-loop number; that needs the robot. Writes ``RUN_DIR/offline.md`` and ``offline.json`` (or
``--out FILE`` and the JSON beside it). Errors a user can fix print one line and exit 2.

* ``closed_loop_tracking`` (a residual corrector: ``+experiment=offline_residual``, or any run of the
  residual MDP with ``--log DIR``): on the held-out rows of its residual log (the log's trajectories,
  split by the same ``env.train_trajectories`` / ``env.heldout_trajectories`` as a database's rows),
  the distance of its offsets from the logged ones and the next error an ARX response model of the
  train rows predicts under each (:func:`~snake_rl.evaluation.logged.residual_replay`, which states
  that these are replay numbers).

A scorer is ``SCORERS[env.kind] = f(run, db, train, held, log=None) -> dict`` (``train``,
``held``: the database's row split; ``log``: ``--log``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Callable, Optional, Sequence

import torch

from snake_rl import atomic
from snake_rl.agents.mpc import MPC_DEFAULTS
from snake_rl.cli.runs import CHECKPOINTS, load_run
from snake_rl.data.importing import has_robot_model
from snake_rl.data.residual_log import n_rows
from snake_rl.dtypes import float_dtype
from snake_rl.errors import ConfigError, cli
from snake_rl.evaluation.logged import CLOSED_LOOP_NOTE, calibration_replay, residual_replay
from snake_rl.tasks.database import database, rows

PROG = "snake_rl.evaluation.offline"


def dataset_scores(run, db, train, held, **_) -> dict:
    """``dataset_tracking``: the task's data-set evaluation (train rows; ``heldout_*`` the held-out rows)."""
    return dict(run.task.evaluate(run.actor, run.cfg, "cpu", 0))


def residual_scores(run, db, train, held, log: Optional[Path] = None) -> dict:
    """``closed_loop_tracking``: :func:`~snake_rl.evaluation.logged.residual_replay` on the run's
    residual log (``env.log``, or the cache's log of its ``env.log_build``; ``log``: another log of
    the same MDP and robot), its rows split by :func:`~snake_rl.tasks.database.rows` over the log's
    rows (:func:`~snake_rl.data.residual_log.n_rows`)."""
    c = run.cfg.env
    trained_on = run.task.residual_log_path(c) if run.cfg.train.offline else None
    scored = c
    if log is not None:
        scored = c.copy()
        scored.log = str(log)
    res = run.task.residual_log(scored)
    n = n_rows(res)
    log_train, log_held = rows(c, n)
    ridge = float(dict(run.cfg.agent.get("mpc") or {}).get("ridge", MPC_DEFAULTS["ridge"]))
    if trained_on is None:
        learner = "online, in closed loop on the simulator (not this log)"
    elif Path(trained_on).absolute() == Path(res.path).absolute():
        seen = run.task.offline_data(run.cfg, "cpu").get("trajectory_id")
        if bool(torch.isin(seen, torch.as_tensor(log_held, dtype=seen.dtype)).any()):
            learner = "every transition of this log (Task.offline_data), the held-out rows included"
        else:
            learner = "the train rows of this log (Task.offline_data), the held-out rows kept from it"
    else:
        learner = f"another log, {trained_on} (Task.offline_data)"
    out = residual_replay(
        res.transitions,
        run.actor,
        log_train,
        log_held,
        offset_bound=float(c.offset_bound),
        feature_scale=float(c.feature_scale),
        ridge=ridge,
        dtype=float_dtype(c.dtype),
    )
    return {
        "log": str(res.path),
        "log_rows": n,
        "rows_are": "the log's trajectories (trajectory_id)",
        "learner_data": learner,
        **out,
    }


#: ``{env.kind: f(run, db, train_rows, heldout_rows, log=None) -> metrics}``: a run's replay metrics
#: (``log``: ``--log``, the residual log to score a closed-loop run on).
SCORERS: dict[str, Callable] = {"dataset_tracking": dataset_scores, "closed_loop_tracking": residual_scores}


def residual_lines(m: dict) -> list[str]:
    """The Markdown of :func:`residual_scores`' result."""
    if "skipped" in m:
        return [f"Residual replay skipped: {m['skipped']}", ""]
    r, p = m["response_model"], m["predicted_next_error"]
    lines = [
        f"Residual replay on the held-out rows {m['heldout_rows']} of the log `{m['log']}` "
        f"({m['heldout_transitions']} transitions; the response model fitted on the {m['train_transitions']} "
        f"transitions of its train rows; the corrector learned from {m['learner_data']}).",
        "",
        f"**{m['statement']}**",
        "",
        "| held-out rows | transitions | learned - logged offset, mean (mm) | max (mm) | logged offset RMS (mm) | "
        "predicted next error, logged offset (mm) | learned offset (mm) | ratio | logged next error (mm) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, b in [("all", _pooled(m)), *m["per_row"].items()]:
        lines.append(
            f"| {name} | {b['transitions']} | {1e3 * b['distance_mean_m']:.3f} | {1e3 * b['distance_max_m']:.3f} | "
            f"{1e3 * b['logged_offset_rms_m']:.3f} | {1e3 * b['predicted_next_error_logged_m']:.3f} | "
            f"{1e3 * b['predicted_next_error_learned_m']:.3f} | {b['predicted_ratio']:.3f} | "
            f"{1e3 * b['logged_next_error_m']:.3f} |"
        )
    lines += [
        "",
        f"Response model (ARX, least squares, ridge {r['ridge']:g}) one-step error on the held-out rows: mean "
        f"{1e3 * r['heldout_one_step_error_mean_m']:.3f} mm, RMS {1e3 * r['heldout_one_step_error_rms_m']:.3f} mm "
        f"(persistence, next error = this error: {1e3 * r['heldout_persistence_error_mean_m']:.3f} mm; the logged "
        f"next error itself: {1e3 * r['heldout_logged_next_error_mean_m']:.3f} mm). Predicted next error ratio "
        f"learned / logged offset: {p['ratio']:.3f}.",
        "",
    ]
    return lines


def _pooled(m: dict) -> dict:
    o, p = m["offsets"], m["predicted_next_error"]
    return {
        "transitions": m["heldout_transitions"],
        "distance_mean_m": o["distance_mean_m"],
        "distance_max_m": o["distance_max_m"],
        "logged_offset_rms_m": o["logged_rms_m"],
        "predicted_next_error_logged_m": p["logged_offset_m"],
        "predicted_next_error_learned_m": p["learned_offset_m"],
        "predicted_ratio": p["ratio"],
        "logged_next_error_m": m["response_model"]["heldout_logged_next_error_mean_m"],
    }


def offline_report(run, run_dir: Path, checkpoint: str, log: Optional[Path] = None) -> tuple[str, dict]:
    """``(markdown, result)`` of a run (see the module docstring)."""
    db = database(run.cfg.env)
    train, held = rows(run.cfg.env, db.n_trajectories)
    kind = run.cfg.env.kind
    scorer = SCORERS.get(kind)
    result = {
        "run_dir": str(run_dir),
        "checkpoint": checkpoint,
        "database": str(db.path),
        "robot_model": has_robot_model(db.meta),
        "train_rows": train,
        "heldout_rows": held,
        "method": scorer(run, db, train, held, log=log)
        if scorer
        else {"skipped": f"no replay metric for env.kind={kind}"},
        "calibration": calibration_replay(db, train, held),
        "note": CLOSED_LOOP_NOTE,
    }
    m = result["method"]
    lines = [
        f"Offline evaluation of `{run_dir}` ({checkpoint} checkpoint) on the logged rows of `{db.path}` "
        f"({'simulated robot' if result['robot_model'] else 'no robot model: imported logs'}); "
        f"train rows {train}, held-out rows {held}.",
        "",
        f"**{CLOSED_LOOP_NOTE}**",
        "",
        *(residual_lines(m) if kind == "closed_loop_tracking" else []),
        "| rows | method | mean error (mm) | logged controller (mm) |",
        "|---|---|---:|---:|",
    ]
    if "mean_error" in m:
        for tag, prefix in (("train", ""), ("held-out", "heldout_")):
            lines.append(
                f"| {tag} | corrector: corrector(x_meas) against x_des | {1e3 * m[f'{prefix}mean_error']:.3f} | "
                f"{1e3 * m[f'{prefix}pid_mean_error']:.3f} |"
            )
    cal = result["calibration"]
    if "skipped" in cal:
        lines.append(f"| - | calibration: skipped ({cal['skipped']}) | | |")
    else:
        lines.append(
            f"| held-out | tip predicted from q, calibrated model - x_meas | {1e3 * cal['calibrated']['mean_error']:.3f} | "
            f"nominal model {1e3 * cal['nominal']['mean_error']:.3f} |"
        )
    return "\n".join(lines) + "\n", result


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=f"python -m {PROG}", description=__doc__.split("\n\n")[0])
    p.add_argument("run_dir", type=Path)
    p.add_argument("--checkpoint", default="last", choices=list(CHECKPOINTS))
    p.add_argument(
        "--out", type=Path, default=None, help="Markdown file (default RUN_DIR/offline.md; the JSON beside it)"
    )
    p.add_argument(
        "--log",
        type=Path,
        default=None,
        help="a residual run (env.kind=closed_loop_tracking): score it on this residual log (default: the run's env.log, "
        "or the cache's log of its env.log_build)",
    )
    p.add_argument("--debug", action="store_true", help="show the traceback of an expected error")
    return p


@cli(PROG)
def main(argv: Optional[Sequence[str]] = None) -> Path:
    args = parser().parse_args(argv)
    run = load_run(args.run_dir, args.checkpoint)
    if args.log is not None and run.cfg.env.kind != "closed_loop_tracking":
        raise ConfigError(
            f"--log scores a residual corrector (env.kind=closed_loop_tracking); this run is {run.cfg.env.kind}"
        )
    text, result = offline_report(run, args.run_dir, args.checkpoint, args.log)
    out = args.out or args.run_dir / "offline.md"
    atomic.write_text(out.with_suffix(".json"), json.dumps(result, indent=2))
    atomic.write_text(out, text)
    print(text)
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
