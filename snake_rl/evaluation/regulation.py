"""Evaluation of set-point regulation (the model-based task): metrics of a greedy rollout, and the
plant conditions beyond training (mismatch, an untrained disturbance, wider starts)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import torch
from omegaconf import OmegaConf
from tensordict import TensorDictBase

from snake_rl.evaluation.mismatch import MISMATCH_CONDITIONS, Condition
from snake_rl.evaluation.rollouts import first_episode_rewards

#: Column order of :func:`regulation_metrics` (the ``eval.csv`` columns of a model-based run).
REGULATION_KEYS = (
    "eval_reward",
    "eval_reward_std",
    "eval_reward_median",
    "final_q",
    "final_qd",
    "settling_time",
    "settled_frac",
    "diverged_frac",
)


def regulation_metrics(td: TensorDictBase, dt: float, settle_tol: float) -> dict[str, float]:
    """Means over the rows of a ``[B, T]`` greedy rollout (keys ``q``, ``qd``, ``next``):

    ``eval_reward`` (first-episode reward; also its std and median, robust to a few diverging
    starts), ``final_q`` / ``final_qd`` (norms at the episode's last step), ``settling_time`` (s:
    the earliest time from which ``|q| <= settle_tol`` holds to the end, 0 for a start already
    inside, the episode duration for a start outside at the end), ``settled_frac``, ``diverged_frac``.
    """
    ep_reward, mask = first_episode_rewards(td)
    last = mask.sum(1) - 1  # index of each row's last step of the first episode
    rows = torch.arange(mask.shape[0], device=mask.device)
    q_norm = td.get(("next", "q")).norm(dim=-1)  # [B, T]
    final_q = q_norm[rows, last]
    final_qd = td.get(("next", "qd")).norm(dim=-1)[rows, last]
    # states at times 0, dt, ..., T dt: the reset state, then each step's next state
    q_all = torch.cat([td.get("q")[:, :1].norm(dim=-1), q_norm], dim=1)
    valid = torch.cat([torch.ones_like(mask[:, :1]), mask], dim=1)
    outside = (q_all > settle_tol) & valid
    j = torch.arange(q_all.shape[1], device=q_all.device).expand_as(outside)
    last_out = torch.where(outside, j, torch.full_like(j, -1)).max(1).values
    settled = last_out < last + 1  # the final state (index last + 1) is inside the band
    duration = (last + 1).to(torch.float64) * dt
    settle_time = torch.where(settled, (last_out + 1).to(torch.float64) * dt, duration)
    diverged = td.get(("next", "terminated")).reshape(mask.shape)[rows, last]
    values = (
        ep_reward.mean(),
        ep_reward.std(unbiased=False),
        ep_reward.median(),
        final_q.mean(),
        final_qd.mean(),
        settle_time.mean(),
        settled.to(torch.float64).mean(),
        diverged.to(torch.float64).mean(),
    )
    return {k: float(v) for k, v in zip(REGULATION_KEYS, values)}


@dataclass(frozen=True)
class PlantCondition(Condition):
    """A :class:`Condition` (link masses times ``mass_scale``, lengths times ``length_scale``) plus
    ``disturbance`` / ``disturbance_scale`` replacing the run's own (None: keep them) and ``init_q``
    (rad) replacing the start range by [-init_q, init_q]."""

    disturbance: Optional[str] = None
    disturbance_scale: Optional[float] = None
    init_q: Optional[float] = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.init_q is not None and not self.init_q > 0:
            raise ValueError(f"PlantCondition.init_q must be > 0 rad, got {self.init_q!r}")

    def apply(self, cfg):
        """A copy of run config ``cfg`` with this condition in ``cfg.env``."""
        cfg = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
        env = cfg.env
        env.mass_scale_range = [float(self.mass_scale)] * 2
        env.length_scale_range = [float(self.length_scale)] * 2
        if self.disturbance is not None:
            env.disturbance = self.disturbance
        if self.disturbance_scale is not None:
            env.disturbance_scale = float(self.disturbance_scale)
        if self.init_q is not None:
            env.init_q_range = [-float(self.init_q), float(self.init_q)]
        return cfg


#: The mismatch conditions, then an untrained constant 1 N m disturbance and wider starts.
PLANT_CONDITIONS = tuple(PlantCondition(c.name, c.length_scale, c.mass_scale) for c in MISMATCH_CONDITIONS) + (
    PlantCondition("constant disturbance 1 N m", disturbance="constant", disturbance_scale=1.0),
    PlantCondition("starts in [-1.5, 1.5] rad", init_q=1.5),
)


def plant_conditions(disturbance: str) -> tuple[PlantCondition, ...]:
    """:data:`PLANT_CONDITIONS` for a run trained with ``disturbance``: a disturbed run gets "no
    disturbance" in place of the (for it nominal) constant 1 N m."""
    if disturbance == "none":
        return PLANT_CONDITIONS
    return tuple(
        PlantCondition("no disturbance", disturbance="none") if c.disturbance is not None else c
        for c in PLANT_CONDITIONS
    )


def plant_conditions_table(rows: Sequence[dict]) -> str:
    """A Markdown table of ``{"condition", "controller", **metrics}`` rows: one line per condition,
    the learned controller beside the baselines (episode reward, final |q| and |qd|, the fraction of
    starts settled within ``train.settle_tol``)."""
    by: dict = {}
    for r in rows:
        by.setdefault(r["condition"], {})[r["controller"]] = r
    ctrls = list(dict.fromkeys(r["controller"] for r in rows))
    cols = [
        ("eval_reward", "episode reward", "{:.1f}"),
        ("final_q", "final abs(q) (rad)", "{:.3f}"),
        ("final_qd", "final abs(qd) (rad/s)", "{:.3f}"),
        ("settled_frac", "settled", "{:.2f}"),
    ]
    head = ["condition"] + [f"{label}, {c}" for c in ctrls for _, label, _ in cols]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for cond, v in by.items():
        cells = [cond] + [fmt.format(v[c][k]) if c in v else "" for c in ctrls for k, _, fmt in cols]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
