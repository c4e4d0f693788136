"""Run outputs: ``metrics.csv`` (one row per training episode), ``eval.csv`` (one row per
evaluation) and a TorchRL logger (``CSVLogger`` under ``<run dir>/logs``, or ``WandbLogger``).

Both CSV files are appended row by row and flushed, so a killed run keeps what it logged; on
resume they are cut back to the rows of the checkpoint's episode count (:meth:`CsvTable.truncate`)
before the run goes on. The column lists are :data:`METRICS_COLUMNS` (documented in
``docs/training.md``) and, for ``eval.csv``, ``episode``, ``requested`` and the evaluator's keys.
"""

from __future__ import annotations

import csv
import math
import os
from typing import Iterable, Optional, Sequence

from omegaconf import DictConfig

METRICS_COLUMNS = (
    "episode",          # 1-based count of completed episodes (over all batched envs)
    "iteration",        # training iteration (one episode per env) that completed it
    "env_index",        # which of the batched envs ran it (-1: mean over envs, offline mode)
    "episode_reward",   # sum of the rewards of the episode
    "average_reward",   # mean episode_reward over the last train.avg_window episodes
    "episode_q0",       # critic's Q(s0, actor(s0)) at the episode's first observation
    "episode_steps",    # steps of the episode
    "loss_critic",      # last critic loss after the updates of the episode's iteration (nan: none yet)
    "loss_actor",       # last actor loss (nan before any)
    "frames",           # env steps collected so far (all envs)
    "updates",          # gradient updates so far
    "steps_per_second",  # env steps / wall time of the iteration (collection + updates)
    "wall_time",        # seconds since the start of the run (not reset by a resume)
)


def _fmt(v) -> str:
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ("nan" if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    return str(v)


class CsvTable:
    """An append-only CSV file with a fixed header."""

    def __init__(self, path: str, columns: Sequence[str]) -> None:
        self.path = path
        self.columns = list(columns)
        self._fh = None

    def open(self, append: bool) -> None:
        exists = append and os.path.exists(self.path) and os.path.getsize(self.path) > 0
        self._fh = open(self.path, "a" if exists else "w", newline="")
        self._writer = csv.writer(self._fh)
        if not exists:
            self._writer.writerow(self.columns)
            self._fh.flush()

    def write(self, row: dict) -> None:
        self._writer.writerow([_fmt(row.get(c, float("nan"))) for c in self.columns])
        self._fh.flush()

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def truncate(self, max_episode: int) -> None:
        """Keep the header and the rows whose ``episode`` is <= ``max_episode`` (atomic rewrite)."""
        if not os.path.exists(self.path):
            return
        with open(self.path, newline="") as fh:
            rows = list(csv.reader(fh))
        if not rows:
            return
        header, body = rows[0], rows[1:]
        i = header.index("episode")
        keep = [r for r in body if r and int(float(r[i])) <= max_episode]
        tmp = self.path + ".tmp"
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header)
            w.writerows(keep)
        os.replace(tmp, self.path)


def read_csv(path: str) -> list[dict]:
    """Rows of a CSV written by :class:`CsvTable`, numbers as floats."""
    with open(path, newline="") as fh:
        out = []
        for row in csv.DictReader(fh):
            out.append({k: float(v) for k, v in row.items()})
        return out


def make_logger(cfg: DictConfig, run_dir: str, config: dict, wandb_id: Optional[str] = None):
    """The TorchRL logger of ``cfg.logger.backend``; wandb gets the resolved ``config`` at init."""
    lg = cfg.logger
    if lg.backend == "csv":
        from torchrl.record.loggers import CSVLogger

        logger = CSVLogger(exp_name="torchrl", log_dir=os.path.join(run_dir, "logs"))
        logger.log_hparams(config)
        return logger
    if lg.backend == "wandb":
        from torchrl.record.loggers import WandbLogger

        kwargs = dict(config=config, tags=list(lg.tags) or None, group=lg.group)
        if lg.entity is not None:
            kwargs["entity"] = lg.entity
        return WandbLogger(
            exp_name=f"{cfg.run_name}-seed{cfg.seed}",
            offline=bool(lg.offline),
            save_dir=run_dir,
            id=wandb_id,
            project=lg.project,
            log_env_packages=False,
            **kwargs,
        )
    raise ValueError(f"logger.backend must be one of ('csv', 'wandb'), got {lg.backend!r}")


def log_scalars(logger, values: dict, step: int, prefix: str = "", skip: Iterable[str] = ()) -> None:
    skip = set(skip)
    for k, v in values.items():
        if k in skip or not isinstance(v, (int, float)) or isinstance(v, bool):
            continue
        if isinstance(v, float) and not math.isfinite(v):
            continue
        logger.log_scalar(f"{prefix}{k}", float(v), step=step)


def finish_logger(logger) -> None:
    """End the logger's run (wandb: ``finish()``, so in-process sweeps do not share a run)."""
    exp = getattr(logger, "experiment", None)
    if exp is not None and hasattr(exp, "finish"):
        exp.finish()
