"""Closed-loop evaluation of a model-based run (the paper's Section 3 regulation task) beyond its
training conditions: plant mismatch (link masses and lengths off by +-20 %), a torque disturbance
the run did not train with, and starts outside the training range, each beside a PD + gravity
compensation baseline and a computed-torque baseline, both knowing only the *nominal* model.

:func:`evaluate_plant_conditions` runs, for every :class:`PlantCondition`, the greedy actor and the
baseline on the same ``n_starts`` random starts of the run's env with that condition applied
(through the env's own options: ``mass_scale_range``, ``length_scale_range``, ``disturbance``,
``init_q_range``), and reports the training evaluator's metrics (``snake_rl.training.evaluation``:
episode reward, final |q| and |qd| after the episode, settling time, settled and diverged
fractions). ``python -m snake_rl.evaluation RUN_DIR`` calls it for a ``snake_arm`` run.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import torch
from omegaconf import OmegaConf
from tensordict.nn import TensorDictModule
from torch import nn

from snake_rl.envs.core import wrap_angle
from snake_rl.evaluation.closed_loop import Condition

#: The PD + gravity baseline's gains (N m / rad, N m s / rad), hand-tuned for the geared-joint arm
#: of ``conf/env/snake_arm.yaml`` (docs/results.md, "Model-based"); ``scripts/model_based_baseline.py`` uses them too.
PD_KP, PD_KD = 8.0, 1.5
#: The computed-torque baseline's gains (1/s^2, 1/s): critically damped at 5 rad/s, the best
#: episode reward of kp in {4, 9, 16, 25, 49, 100} x damping ratio {0.7, 1} on 64 nominal starts
#: (-73.5; docs/evaluation.md).
CT_KP, CT_KD = 25.0, 10.0


@dataclass(frozen=True)
class PlantCondition(Condition):
    """One evaluation condition: the data-driven closed loop's :class:`Condition` (every env of the
    evaluation gets link masses times ``mass_scale`` and lengths times ``length_scale``, checked
    > 0 there), plus ``disturbance`` / ``disturbance_scale`` replacing the run's own (None: keep
    them) and ``init_q`` (rad) replacing the start range by [-init_q, init_q]."""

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


DEFAULT_PLANT_CONDITIONS = (
    PlantCondition("nominal"),
    PlantCondition("masses +20 %", mass_scale=1.2),
    PlantCondition("masses -20 %", mass_scale=0.8),
    PlantCondition("lengths +20 %", length_scale=1.2),
    PlantCondition("lengths -20 %", length_scale=0.8),
    PlantCondition("constant disturbance 1 N m", disturbance="constant", disturbance_scale=1.0),
    PlantCondition("starts in [-1.5, 1.5] rad", init_q=1.5),
)


def default_conditions(cfg) -> tuple[PlantCondition, ...]:
    """:data:`DEFAULT_PLANT_CONDITIONS` for run config ``cfg``; a run trained with a disturbance
    gets "no disturbance" in place of the (then nominal) constant 1 N m."""
    if cfg.env.disturbance == "none":
        return DEFAULT_PLANT_CONDITIONS
    return tuple(PlantCondition("no disturbance", disturbance="none") if c.disturbance is not None else c
                 for c in DEFAULT_PLANT_CONDITIONS)


class PDGravity(nn.Module):
    """``tau = clip(G_nominal(q) - kp wrap(q - q_target) - kd qd, +-tau_max)``: PD with the nominal
    model's gravity torque (``dynamics``), reading the env's ``q`` and ``qd`` entries."""

    def __init__(self, dynamics, q_target, tau_max: torch.Tensor, kp: float = PD_KP, kd: float = PD_KD) -> None:
        super().__init__()
        self.dynamics, self.kp, self.kd = dynamics, float(kp), float(kd)
        self.register_buffer("tau_max", torch.as_tensor(tau_max).clone())
        # a float, per-coordinate values or per-row targets (broadcast against q)
        self.register_buffer("q_target", torch.as_tensor(q_target, dtype=self.tau_max.dtype).clone())

    def forward(self, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        tau = self.dynamics.gravity(q) - self.kp * wrap_angle(q - self.q_target) - self.kd * qd
        return torch.maximum(torch.minimum(tau, self.tau_max), -self.tau_max)


class ComputedTorqueRegulator(PDGravity):
    """``tau = clip(H(q) v + C(q, qd) qd + G(q) + D qd, +-tau_max)`` with ``v = -kp wrap(q - q_target)
    - kd qd`` of the *nominal* model (its inverse dynamics at qdd = v): with the exact model and no
    saturation the error obeys e'' + kd e' + kp e = 0. Gains in 1/s^2 and 1/s."""

    def forward(self, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        v = -self.kp * wrap_angle(q - self.q_target) - self.kd * qd
        tau = self.dynamics.inverse_dynamics(q, qd, v)
        return torch.maximum(torch.minimum(tau, self.tau_max), -self.tau_max)


def _baseline_policy(cls, cfg, kp: float, kd: float) -> TensorDictModule:
    from snake_rl.training.envs import make_base_env

    if cfg.env.get("q_target_range") is not None:
        raise ValueError(f"{cls.__name__} needs a fixed env.q_target (env.q_target_range must be null)")
    env = make_base_env(PlantCondition("nominal").apply(cfg), 1, seed=0)
    module = cls(env.core.base_dynamics, cfg.env.q_target, env.action_spec_unbatched.high, kp, kd)
    return TensorDictModule(module, in_keys=["q", "qd"], out_keys=["action"])


def pd_gravity_policy(cfg, kp: float = PD_KP, kd: float = PD_KD) -> TensorDictModule:
    """The PD + gravity baseline as a TorchRL policy for the env of ``cfg`` (nominal model, fixed ``q_target``)."""
    return _baseline_policy(PDGravity, cfg, kp, kd)


def computed_torque_policy(cfg, kp: float = CT_KP, kd: float = CT_KD) -> TensorDictModule:
    """The computed-torque baseline (:class:`ComputedTorqueRegulator`) as a TorchRL policy."""
    return _baseline_policy(ComputedTorqueRegulator, cfg, kp, kd)


def evaluate_plant_conditions(actor, cfg, conditions: Optional[Sequence[PlantCondition]] = None,
                              n_starts: Optional[int] = None, baseline: bool = True,
                              device: torch.device | str = "cpu", start_seed: Optional[int] = None) -> list[dict]:
    """One row per (condition, controller): ``{"condition", "controller", **metrics}`` with the
    ``snake_arm`` evaluator's metrics; ``controller`` is ``"learned"`` (the greedy ``actor``),
    ``"pd_gravity"`` (:func:`pd_gravity_policy`) or ``"computed_torque"`` (:func:`computed_torque_policy`;
    both baselines know only the nominal model; ``baseline=False`` leaves them out). ``conditions`` default: :func:`default_conditions`.
    ``n_starts`` (default ``cfg.train.eval_envs``) random starts, the same for both controllers:
    the env's reset draws with generator seed ``start_seed`` (default: the run's evaluation seed,
    :func:`snake_rl.training.evaluation.eval_seed`), so runs of different seeds can be compared on
    the same starts."""
    from snake_rl.training.evaluation import EVAL_SEED_OFFSET, evaluate

    if cfg.env.kind != "snake_arm":
        raise ValueError(f"evaluate_plant_conditions needs a snake_arm run, got env.kind={cfg.env.kind!r}")
    conditions = default_conditions(cfg) if conditions is None else conditions
    controllers = [("learned", actor)]
    if baseline:
        controllers += [("pd_gravity", pd_gravity_policy(cfg)), ("computed_torque", computed_torque_policy(cfg))]
    rows = []
    for cond in conditions:
        c = cond.apply(cfg)
        if n_starts is not None:
            c.train.eval_envs = int(n_starts)
        if start_seed is not None:  # eval_seed(c) = (c.seed + offset) mod 2**32 = start_seed
            c.seed = (int(start_seed) - EVAL_SEED_OFFSET) % 2**32
        for name, policy in controllers:
            rows.append({"condition": cond.name, "controller": name, **evaluate(policy, c, device)})
    return rows


def plant_conditions_table(rows: Sequence[dict]) -> str:
    """A Markdown table of :func:`evaluate_plant_conditions`'s rows: one line per condition, the
    learned controller beside the baselines (episode reward, final |q| and |qd|; the rest in the JSON)."""
    by = {}
    for r in rows:
        by.setdefault(r["condition"], {})[r["controller"]] = r
    ctrls = [c for c in ("learned", "pd_gravity", "computed_torque") if any(c in v for v in by.values())]
    cols = [("eval_reward", "episode reward", "{:.1f}"), ("final_q", "final abs(q) (rad)", "{:.3f}"),
            ("final_qd", "final abs(qd) (rad/s)", "{:.3f}")]
    head = ["condition"] + [f"{label}, {c}" for c in ctrls for _, label, _ in cols]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for cond, v in by.items():
        cells = [cond] + [fmt.format(v[c][k]) if c in v else "" for c in ctrls for k, _, fmt in cols]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
