"""Evaluation of the greedy actor during training, pluggable per env kind.

:func:`register_evaluator` ``(kind, fn)`` with ``fn(actor, cfg, device, seed) -> dict[str, float]``;
:func:`evaluate` dispatches on ``cfg.env.kind``. The loop writes one row per evaluation to
``eval.csv``: the episode count, then the metric columns of the dict (keep the keys fixed for a
kind). Evaluations use their own env and seed (``eval_seed``), so they do not touch the training
streams, and every evaluation of a run sees the same starts.

The ``snake_arm`` evaluator runs ``train.eval_envs`` random starts for one episode each with the
deterministic actor and reports means over the starts of: ``eval_reward`` (episode reward; also its std and median, robust to
a few diverging starts whose rewards are huge),
``final_q`` and ``final_qd`` (Euclidean norms of q and qd at the last step), ``settling_time``
(s: the earliest time from which |q| stays within ``train.settle_tol`` rad until the episode's end,
0 for a start already inside; a start that is outside at the end counts the episode duration), ``settled_frac`` and ``diverged_frac``.
"""

from __future__ import annotations

import inspect
import math
from typing import Callable, Dict, Optional

import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from snake_rl.training.envs import episode_steps, make_env

Evaluator = Callable[..., Dict[str, float]]
_EVALUATORS: Dict[str, Evaluator] = {}
EVAL_SEED_OFFSET = 1_000_003  # eval seed = cfg.seed + this: a stream apart from the training env's


_SCORES: Dict[str, tuple[str, bool]] = {}
_KEYWORDS: Dict[str, set] = {}  # the optional keywords (episode, run_dir) each evaluator takes


def register_evaluator(kind: str, fn: Evaluator, score: Optional[tuple[str, bool]] = None) -> None:
    """Register the evaluator of env ``kind``: ``fn(actor, cfg, device, seed) -> dict``; an
    evaluator with ``episode`` / ``run_dir`` keywords also gets the training episode count and
    the run directory (for its figures). ``score`` = ``(metric key, higher_is_better)`` ranks
    evaluations for ``train.keep_best`` (:func:`eval_score`)."""
    _EVALUATORS[kind] = fn
    _KEYWORDS[kind] = {k for k in ("episode", "run_dir") if k in inspect.signature(fn).parameters}
    if score is not None:
        _SCORES[kind] = (str(score[0]), bool(score[1]))


def eval_score(kind: str, metrics: Dict[str, float]) -> Optional[float]:
    """The evaluation's score (higher is better) for env ``kind``, or None (no score registered,
    or the metric is missing or not finite)."""
    if kind not in _SCORES:
        return None
    key, higher = _SCORES[kind]
    v = metrics.get(key)
    if v is None or not math.isfinite(float(v)):
        return None
    return float(v) if higher else -float(v)


def eval_seed(cfg) -> int:
    return (int(cfg.seed) + EVAL_SEED_OFFSET) % 2**32


def evaluate(actor, cfg, device: torch.device | str = "cpu", episode: Optional[int] = None,
             run_dir: Optional[str] = None) -> Dict[str, float]:
    """Metrics of the greedy ``actor`` on ``cfg.env`` (dispatch on ``cfg.env.kind``). ``episode``
    (the training episode count) and ``run_dir`` go to evaluators that take such keywords (the
    ``dataset_tracking`` evaluator names its figures after the episode)."""
    kind = cfg.env.kind
    if kind not in _EVALUATORS:
        raise ValueError(f"no evaluator registered for env.kind {kind!r}; registered: {sorted(_EVALUATORS)}")
    kwargs = {k: v for k, v in (("episode", episode), ("run_dir", run_dir)) if v is not None and k in _KEYWORDS[kind]}
    return _EVALUATORS[kind](actor, cfg, torch.device(device), eval_seed(cfg), **kwargs)


@torch.no_grad()
def greedy_rollout(actor, cfg, n_envs: int, device: torch.device, seed: int) -> TensorDictBase:
    """One episode on ``n_envs`` fresh envs with the deterministic actor; td of shape [n_envs, T]."""
    env = make_env(cfg, n_envs, device, seed)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.rollout(episode_steps(cfg), actor, break_when_any_done=False, auto_reset=True)
    env.close()
    return td


def first_episode_mask(done: torch.Tensor) -> torch.Tensor:
    """[B, T] bool: steps up to and including each row's first ``done`` (all steps if none)."""
    done = done.reshape(done.shape[0], done.shape[1]).to(torch.int64)
    before = torch.cumsum(done, dim=1) - done  # dones strictly before each step
    return before == 0


def _snake_arm_evaluator(actor, cfg, device: torch.device, seed: int) -> Dict[str, float]:
    td = greedy_rollout(actor, cfg, cfg.train.eval_envs, device, seed)
    mask = first_episode_mask(td.get(("next", "done")))
    reward = td.get(("next", "reward")).squeeze(-1)
    ep_reward = torch.where(mask, reward, torch.zeros_like(reward)).sum(1)
    last = mask.sum(1) - 1  # index of each row's last step of the first episode
    rows = torch.arange(mask.shape[0], device=mask.device)
    q = td.get(("next", "q"))
    qd = td.get(("next", "qd"))
    q_norm = q.norm(dim=-1)  # [B, T]
    final_q = q_norm[rows, last]
    final_qd = qd.norm(dim=-1)[rows, last]
    dt = float(cfg.env.dt)
    # states at times 0, dt, ..., (T) dt: the reset state, then each step's next state
    q_all = torch.cat([td.get("q")[:, :1].norm(dim=-1), q_norm], dim=1)
    valid = torch.cat([torch.ones_like(mask[:, :1]), mask], dim=1)
    outside = (q_all > cfg.train.settle_tol) & valid
    j = torch.arange(q_all.shape[1], device=q_all.device).expand_as(outside)
    last_out = torch.where(outside, j, torch.full_like(j, -1)).max(1).values
    settled = last_out < last + 1  # the final state (index last + 1) is inside the band
    duration = (last + 1).to(torch.float64) * dt
    settle_time = torch.where(settled, (last_out + 1).to(torch.float64) * dt, duration)
    diverged = td.get(("next", "terminated")).squeeze(-1)[rows, last]
    return {
        "eval_reward": float(ep_reward.mean()),
        "eval_reward_std": float(ep_reward.std(unbiased=False)),
        "eval_reward_median": float(ep_reward.median()),
        "final_q": float(final_q.mean()),
        "final_qd": float(final_qd.mean()),
        "settling_time": float(settle_time.mean()),
        "settled_frac": float(settled.to(torch.float64).mean()),
        "diverged_frac": float(diverged.to(torch.float64).mean()),
    }


register_evaluator("snake_arm", _snake_arm_evaluator, score=("eval_reward", True))
