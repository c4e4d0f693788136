"""A trained run as the tools see it: its config, task, env and the actor of a checkpoint.

The agents, tasks and training packages are held as lazy packages (:mod:`snake_rl.lazy`): importing
this module (a tool's ``--help``) imports none of torch, TorchRL or TensorDict; loading a run does.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Optional

from omegaconf import DictConfig, OmegaConf

import snake_rl.agents as agents
import snake_rl.tasks as tasks
import snake_rl.training as training
from snake_rl.errors import UserError

if TYPE_CHECKING:
    from torchrl.envs import EnvBase

    from snake_rl.tasks import Task

CHECKPOINTS = ("last", "best")


@dataclass
class Run:
    """``actor`` (the trained greedy policy), ``cfg`` (the run's config), ``task``, ``env`` (a
    one-row base env of the run's config; None for a run with no simulator, learned from the logs of
    a robot with no model: :meth:`~snake_rl.tasks.base.Task.simulated`) and ``checkpoint`` (the file
    the actor came from)."""

    actor: object
    cfg: DictConfig
    task: Task
    env: Optional[EnvBase]
    checkpoint: Path


def checkpoint_file(run_dir: Path, which: str = "last") -> Path:
    """``RUN_DIR/checkpoints/last.pt`` or ``best.pt`` (``train.keep_best``), which must exist."""
    if which not in CHECKPOINTS:
        raise UserError(f"--checkpoint must be one of {CHECKPOINTS}, got {which!r}")
    if not Path(run_dir).is_dir():
        raise UserError(f"{run_dir}: no such run directory")
    ckpt = training.checkpoint
    path = Path(ckpt.checkpoint_path(str(run_dir)) if which == "last" else ckpt.best_checkpoint_path(str(run_dir)))
    if not path.is_file():
        hint = " (train.keep_best was off, or the run had no scored evaluation)" if which == "best" else ""
        raise UserError(f"{path}: no {which} checkpoint{hint}")
    return path


def load_run(run_dir: Path, which: str = "last") -> Run:
    """The run in ``run_dir`` with the actor of its ``which`` checkpoint (its config in today's layout:
    :func:`~snake_rl.training.checkpoint.config_of` applies :func:`~snake_rl.tasks.spec.upgrade_config`,
    so a run saved with ``env.kind: dataset_tracking`` and ``env.corrector.mode: online`` loads as a
    ``closed_loop_tracking`` run)."""
    path = checkpoint_file(Path(run_dir), which)
    ckpt = training.checkpoint
    payload = ckpt.load(str(path), kind=which)
    cfg = OmegaConf.create(ckpt.config_of(payload))
    task = tasks.get_task(cfg.env.kind)
    env = task.make_env(cfg.env, 1, seed=0) if task.simulated(cfg.env) else None
    agent = agents.make_agent(cfg, *task.agent_specs(cfg.env, env))
    ckpt.load_agent(agent, payload, str(path))
    return Run(agent.actor, cfg, task, env, path)


def load_actor(run_dir: Path, which: str = "last"):
    """``(actor, cfg, env)`` of a run (:func:`load_run`)."""
    run = load_run(run_dir, which)
    return run.actor, run.cfg, run.env
