"""Scores on logged rows, without a simulator: what can be said of a method from a log alone.

A database imported from a robot's logs (:mod:`snake_rl.data.importing`) has no model of its
robot, so no closed loop can be run on it. What a log does allow is a *replay*: compare what a
method would output on the logged inputs with what was logged. :data:`CLOSED_LOOP_NOTE` is the
statement every such score carries; the tool is ``python -m snake_rl.evaluation.offline RUN_DIR``.

:func:`calibration_replay`: the least-squares kinematic calibration
(:func:`~snake_rl.controllers.calibration.calibrate`) fitted on the train rows' (joint reading,
measured tip) pairs and scored on the held-out rows' pairs: how well the calibrated model predicts
the measured tip from the readings, against the nominal model's prediction.

:func:`residual_replay`: a residual corrector (the online corrector's MDP, learned from a residual
log, :mod:`snake_rl.data.residual_log`) on the held-out rows of its log: how far its offsets are
from the logged ones, and the next measured error that a response model of the log's train rows
(the ARX error model of the model-based peer, :func:`snake_rl.agents.mpc.fit_arx`) predicts under
the logged and under the learned offset. :data:`RESIDUAL_REPLAY_NOTE` says what these numbers are.
"""

from __future__ import annotations

from typing import Sequence

import torch
from tensordict import TensorDictBase

from snake_rl.agents.mpc import ErrorModel, fit_arx
from snake_rl.controllers.calibration import calibrate
from snake_rl.data.build import make_arm
from snake_rl.envs.closed_loop_tracking import next_offset
from snake_rl.evaluation.dataset import apply_actor

CLOSED_LOOP_NOTE = (
    "Scored on logged rows without a simulator: a replay of the log, not a closed loop. A corrector's "
    "set-points change what the robot does next, which no log records, so these numbers bound nothing "
    "about tracking; the real closed-loop number needs the robot (for a database built in simulation: "
    "python -m snake_rl.evaluation RUN_DIR)."
)


RESIDUAL_REPLAY_NOTE = (
    "Replay numbers: the learned offsets are computed on the logged observations of the held-out rows "
    "and compared with the logged offsets, and the next measured error under each is the one-step "
    "prediction of a linear (ARX) error-response model fitted by least squares to the log's train rows. "
    "Neither is a tracking error: a different offset changes every later sample, which the log does not "
    "hold and a one-step model does not follow. The real closed-loop number needs the robot (or, for a "
    "log recorded in simulation, the simulator: python -m snake_rl.evaluation RUN_DIR)."
)


def joint_readings_logged(db) -> bool:
    """Whether the database holds joint readings (an import without them stores zeros and lists ``q`` as absent)."""
    absent = ((db.meta.get("extra") or {}).get("import") or {}).get("absent", [])
    return "q" not in absent


def calibration_replay(db, train_rows: Sequence[int], held_rows: Sequence[int]) -> dict:
    """The calibration fitted on ``train_rows`` and scored on ``held_rows`` of ``db``: RMS (m, per
    axis) and mean Euclidean error of the tip predicted from the joint readings against the
    measured tip, nominal and calibrated; ``{"skipped": reason}`` without joint readings or rows."""
    if not joint_readings_logged(db):
        return {"skipped": "no joint readings in the log (columns.q absent): calibration needs (q, x_meas) pairs"}
    if not train_rows or not held_rows:
        return {"skipped": f"needs train and held-out rows, got {list(train_rows)} and {list(held_rows)}"}
    dyn = make_arm(db.meta["config"])
    s = db.samples
    train, held = torch.tensor(list(train_rows)), torch.tensor(list(held_rows))
    model = calibrate(dyn, s.get("q")[train], s.get("x_meas")[train])
    q = s.get("q")[held].to(torch.float64).reshape(-1, dyn.n_dof)
    x = s.get("x_meas")[held].to(torch.float64).reshape(-1, 3)
    nominal = dyn.tip_position(q.to(dyn.dtype)).to(torch.float64) - x
    calibrated = model.tip(q).to(torch.float64) - x

    def stats(e: torch.Tensor) -> dict:
        return {"rms_per_axis": float(e.pow(2).mean().sqrt()), "mean_error": float(e.norm(dim=-1).mean())}

    return {
        "train_rows": list(train_rows),
        "heldout_rows": list(held_rows),
        "nominal": stats(nominal),
        "calibrated": stats(calibrated),
        "fit": model.to_dict(),
    }


def _norm_stats(v: torch.Tensor) -> dict:
    """Mean and max Euclidean norm (m) of the rows of ``v`` (n, 3), and their RMS."""
    n = v.norm(dim=-1)
    return {"mean_m": float(n.mean()), "max_m": float(n.max()), "rms_m": float(n.pow(2).mean().sqrt())}


def residual_replay(
    transitions: TensorDictBase,
    actor,
    train_rows: Sequence[int],
    held_rows: Sequence[int],
    *,
    offset_bound: float,
    feature_scale: float,
    ridge: float,
    dtype: torch.dtype = torch.float32,
) -> dict:
    """Replay metrics of the residual corrector ``actor`` on a residual log's ``transitions``.

    Rows are the log's trajectories (``trajectory_id``): the response model is fitted on the
    transitions of ``train_rows``, every score is taken on those of ``held_rows``:

    * ``offsets``: ``|u_learned - u_logged|`` (m; ``u_learned`` the actor's greedy action
      (:func:`~snake_rl.evaluation.dataset.apply_actor`) on the logged observation, applied as the env applies it: clipped to the bound) and the logged offsets' own
      norm, pooled and ``per_row``;
    * ``response_model``: the ARX error model (:func:`~snake_rl.agents.mpc.fit_arx`, ``ridge``) of
      the train rows; its one-step error on the held-out rows against the logged next error;
    * ``predicted_next_error``: the model's next measured error norm (m) under the logged and the
      learned offset, and their ratio (learned / logged; below 1: the model predicts a reduction).

    ``{"skipped": reason}`` when the train or held-out rows hold no transition.
    """
    traj = transitions.get("trajectory_id")
    train_mask = torch.isin(traj, torch.as_tensor(list(train_rows), dtype=traj.dtype))
    held_mask = torch.isin(traj, torch.as_tensor(list(held_rows), dtype=traj.dtype))
    if not bool(train_mask.any()) or not bool(held_mask.any()):
        present = sorted(int(r) for r in traj.unique())
        return {
            "skipped": f"needs transitions on train rows {list(train_rows)} and held-out rows {list(held_rows)}; "
            f"the log's transitions lie on rows {present} (set env.heldout_trajectories to rows it holds)"
        }
    train, held = transitions[train_mask], transitions[held_mask]
    obs = held.get("observation")
    act = apply_actor(actor, obs.to(dtype), action_dim=3)  # greedy: exploration off, as in closed loop
    zero = torch.zeros(obs.shape[0], 3, dtype=torch.float64)
    u_learned = next_offset(act.to(torch.float64), zero, "offset", offset_bound, 0.0) / offset_bound
    u_logged = held.get("action").to(torch.float64)
    model = ErrorModel(int(obs.shape[-1])).double()
    with torch.no_grad():
        fit = fit_arx(model, train, ridge)
        o64 = obs.to(torch.float64)
        x_des, ahead, e, up = model.parts(o64)
        e_next = model.parts(held.get(("next", "observation")).to(torch.float64))[2]
        pred_logged = model(e, u_logged, up, ahead, x_des)
        pred_learned = model(e, u_learned, up, ahead, x_des)
    s = float(feature_scale)
    held_traj = held.get("trajectory_id")

    def block(sel) -> dict:
        d = (u_learned[sel] - u_logged[sel]) * offset_bound
        logged = _norm_stats(u_logged[sel] * offset_bound)
        p_log = _norm_stats(pred_logged[sel] * s)["mean_m"]
        p_new = _norm_stats(pred_learned[sel] * s)["mean_m"]
        return {
            "transitions": int(sel.sum()),
            "distance_mean_m": _norm_stats(d)["mean_m"],
            "distance_max_m": _norm_stats(d)["max_m"],
            "logged_offset_rms_m": logged["rms_m"],
            "learned_offset_rms_m": _norm_stats(u_learned[sel] * offset_bound)["rms_m"],
            "predicted_next_error_logged_m": p_log,
            "predicted_next_error_learned_m": p_new,
            "predicted_ratio": p_new / p_log if p_log > 0 else float("nan"),
            "logged_next_error_m": _norm_stats(e_next[sel] * s)["mean_m"],
        }

    every = torch.ones(obs.shape[0], dtype=torch.bool)
    pooled = block(every)
    one_step = _norm_stats((pred_logged - e_next) * s)
    return {
        "train_rows": list(train_rows),
        "heldout_rows": list(held_rows),
        "train_transitions": int(train_mask.sum()),
        "heldout_transitions": int(held_mask.sum()),
        "offsets": {
            "distance_mean_m": pooled["distance_mean_m"],
            "distance_max_m": pooled["distance_max_m"],
            "logged_rms_m": pooled["logged_offset_rms_m"],
            "learned_rms_m": pooled["learned_offset_rms_m"],
        },
        "response_model": {
            "model": "arx",
            "ridge": float(ridge),
            "fitted_on": "train rows",
            "train_rms_m": fit["arx_rms"] * s,
            "train_persistence_rms_m": fit["persistence_rms"] * s,
            "heldout_one_step_error_mean_m": one_step["mean_m"],
            "heldout_one_step_error_rms_m": one_step["rms_m"],
            "heldout_persistence_error_mean_m": _norm_stats((e - e_next) * s)["mean_m"],
            "heldout_logged_next_error_mean_m": pooled["logged_next_error_m"],
        },
        "predicted_next_error": {
            "logged_offset_m": pooled["predicted_next_error_logged_m"],
            "learned_offset_m": pooled["predicted_next_error_learned_m"],
            "ratio": pooled["predicted_ratio"],
        },
        "per_row": {str(int(r)): block(held_traj == r) for r in held_rows if bool((held_traj == r).any())},
        "statement": RESIDUAL_REPLAY_NOTE,
    }


__all__ = ["CLOSED_LOOP_NOTE", "RESIDUAL_REPLAY_NOTE", "calibration_replay", "joint_readings_logged", "residual_replay"]
