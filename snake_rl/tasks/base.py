"""What a task is: one object holding its env config schema, env factory, evaluator, baselines and score.

A task is selected by ``cfg.env.kind``; :data:`snake_rl.tasks.TASKS` lists them. Its config part
(name, schema, range checks, evaluation options) is a torch-free :class:`~snake_rl.tasks.spec.TaskSpec`
in :mod:`snake_rl.tasks.spec`, listed in :data:`~snake_rl.tasks.spec.TASK_SPECS`; the task subclasses
it and :class:`Task`, sets the class attributes, implements the methods, and is added to that table
(``docs/architecture.md``, "Adding a task").
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, ClassVar, Mapping, Optional

import torch
from tensordict import TensorDictBase
from torchrl.data import TensorSpec
from torchrl.envs import EnvBase

from snake_rl.data.augment import Reflection
from snake_rl.errors import ConfigError
from snake_rl.evaluation.rollouts import first_episode_rewards, greedy_rollout
from snake_rl.tasks.spec import TaskSpec

#: The evaluation env's seed is ``cfg.seed + EVAL_SEED_OFFSET``: a stream apart from the training env's.
EVAL_SEED_OFFSET = 1_000_003


def eval_seed(cfg) -> int:
    """The seed of a run's evaluation env (every evaluation of a run sees the same starts)."""
    return (int(cfg.seed) + EVAL_SEED_OFFSET) % 2**32


class Evaluation(dict):
    """What :meth:`Task.evaluate` returns: the metrics (this dict itself: one ``eval.csv`` row, so
    every caller that reads metrics reads it as before) and ``figures``, ``{name: path}`` of the
    figures the evaluation wrote. A figure's name is the same at every evaluation of a run (e.g.
    ``fig12_row0``): the loggers show one image series per name (``figures/<name>``)."""

    def __init__(self, metrics: Optional[Mapping] = None, figures: Optional[Mapping[str, Any]] = None) -> None:
        super().__init__(metrics or {})
        self.figures: dict[str, str] = {str(k): str(v) for k, v in (figures or {}).items()}


class Task(TaskSpec):
    """One task of the training entry point: its spec (``name``, ``schema``, ``validate``,
    ``reflection_signs``, ``evaluation_options``: :class:`~snake_rl.tasks.spec.TaskSpec`) and
    class attributes:

    * ``score_key``, ``higher_is_better``: the evaluation metric that ranks evaluations (``train.keep_best``);
    * ``baseline_name``: the classical controller its evaluations are compared with;
    * ``score_measure``, ``baseline_measure``: what the score and the baseline's number measure (None:
      the same quantity, e.g. both a reward or both a closed-loop tracking error); where they differ
      the end-of-run summary states both and draws no verdict.
    """

    score_key: ClassVar[str]
    higher_is_better: ClassVar[bool]
    baseline_name: ClassVar[str]
    score_measure: ClassVar[Optional[str]] = None
    baseline_measure: ClassVar[Optional[str]] = None

    # ------------------------------------------------------------------ config and env
    def make_env(
        self, env_cfg, batch_size: int, device: torch.device | str = "cpu", seed: Optional[int] = None
    ) -> EnvBase:
        """The batched base env (``batch_size=[B]``; keys ``observation``, a bounded ``action``,
        ``reward``, ``done`` / ``terminated`` / ``truncated``; seeded ``torch.Generator`` s)."""
        raise NotImplementedError

    def simulated(self, env_cfg) -> bool:
        """Whether :meth:`make_env` can build the env of ``env_cfg`` (a simulator of its robot exists).
        False for a task learned from the logs of a robot with no model: its offline training
        (``train.offline=true``) runs with no env (no monitoring episodes, no evaluation during
        training; :meth:`agent_specs` gives the agent's specs) and its evaluation is the offline one
        (``python -m snake_rl.evaluation.offline RUN_DIR``). True by default."""
        return True

    def agent_specs(self, env_cfg, env: Optional[EnvBase] = None) -> tuple[int, TensorSpec]:
        """``(observation size, unbatched action spec)`` the agent is built with: those of ``env`` (an
        env of ``env_cfg``; None: a one-row env built here)."""
        env = env if env is not None else self.make_env(env_cfg, 1, seed=0)
        return int(env.observation_spec["observation"].shape[-1]), env.action_spec_unbatched

    def episode_steps(self, env_cfg) -> int:
        """Steps of one full episode (the collection length of one training iteration)."""
        raise NotImplementedError

    def sample_time(self, env_cfg) -> Optional[float]:
        """The env's sample time in seconds (the OU noise's dt), or None."""
        return None

    def reflection(self, env_cfg) -> Reflection:
        """The reflection that maps the env of ``env_cfg`` onto itself (``buffer.augment=reflection``,
        :mod:`snake_rl.data.augment`) from :meth:`reflection_signs`, which raises :class:`ConfigError`
        naming the field when there is none."""
        obs_sign, action_sign = self.reflection_signs(env_cfg)
        return Reflection(obs_sign=obs_sign, action_sign=action_sign)

    def prepare(self, cfg, progress: bool = True) -> None:
        """Make what the run's env needs and the config names but does not find (e.g. a database to
        build), in this process, before the loop (:class:`~snake_rl.training.Trainer` calls it once,
        after its refusals). :meth:`make_env` and the evaluators never build anything. Nothing by default."""

    # ------------------------------------------------------------------ evaluation
    def evaluate(
        self, actor, cfg, device: torch.device, seed: int, episode: Optional[int] = None, run_dir: Optional[str] = None
    ) -> Evaluation:
        """Metrics of the greedy ``actor`` (one ``eval.csv`` row; keep the keys fixed for a task) and
        the figures it wrote (:class:`Evaluation`). ``episode`` and ``run_dir`` name the figures an
        evaluation may write; without ``run_dir`` it writes none."""
        raise NotImplementedError

    def greedy_episodes(self, env: EnvBase, actor, steps: int) -> tuple[TensorDictBase, torch.Tensor, torch.Tensor]:
        """``(td, reward, mask)``: ``steps`` greedy steps of ``actor`` on ``env`` (td ``[B, steps]``),
        each row's first-episode reward ``[B]`` and its steps ``[B, steps]`` (the offline loop's
        episode row; :func:`~snake_rl.evaluation.rollouts.greedy_rollout`)."""
        td = greedy_rollout(env, actor, steps)
        reward, mask = first_episode_rewards(td)
        return td, reward, mask

    def score(self, metrics: dict) -> Optional[float]:
        """The evaluation's score, higher is better (None: the metric is missing or not finite)."""
        v = metrics.get(self.score_key)
        if v is None or not math.isfinite(float(v)):
            return None
        return float(v) if self.higher_is_better else -float(v)

    def baseline_metrics(self, cfg, device: torch.device, seed: int) -> dict[str, float]:
        """The classical baseline's metrics in the same evaluation as :meth:`evaluate` (same starts or rows)."""
        raise NotImplementedError

    def offline_data(self, cfg, device: torch.device) -> TensorDictBase:
        """Transitions ``[N]`` (keys ``observation``, ``action``, ``("next", ...)``) for ``train.offline=true``."""
        raise ConfigError(
            f"config field train.offline must be false for env.kind={self.name}: this task has no offline data set"
        )

    # ------------------------------------------------------------------ closed-loop evaluation
    def evaluate_closed_loop(
        self, actor, cfg, env: EnvBase, options, run_dir: Path, checkpoint: str = "last"
    ) -> tuple[str, Any]:
        """``(markdown, rows)`` of the closed-loop evaluation of a trained run (``python -m snake_rl.evaluation``):
        ``options`` an instance of the task's :attr:`evaluation_options` dataclass; ``run_dir`` and
        ``checkpoint`` (``last`` or ``best``) name the run in the text."""
        raise NotImplementedError
