"""Run outputs: ``metrics.csv`` (one row per training episode), ``eval.csv`` (one row per
evaluation) and a TorchRL logger behind :class:`RunLogger` (``CSVLogger`` under ``<run dir>/logs``,
``WandbLogger`` offline under ``<run dir>/wandb``, ``TensorboardLogger`` under ``<run dir>/tensorboard``):
one log call per episode (``train/*``) and per evaluation (``eval/*``, figures as ``figures/*``),
with ``episode`` as wandb's step metric; see ``docs/dashboards.md``.

Both CSV files are appended row by row and flushed, so a killed run keeps what it logged; on
resume they are cut back to the rows of the checkpoint's episode count (:meth:`CsvTable.truncate`)
before the run goes on. The column lists are :data:`METRICS_COLUMNS` (documented in
``docs/training.md``) and, for ``eval.csv``, ``episode``, ``requested`` and the evaluator's keys.
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path
from typing import Iterable, Mapping, Optional, Sequence

import numpy as np
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig
from PIL import Image
from torchrl.record.loggers import CSVLogger, TensorboardLogger, WandbLogger

from snake_rl.errors import ConfigError
from snake_rl.training.disk import writing

METRICS_COLUMNS = (
    "episode",  # 1-based count of completed episodes (over all batched envs)
    "iteration",  # training iteration (one episode per env) that completed it
    "env_index",  # which of the batched envs ran it (-1: mean over envs, offline mode)
    "episode_reward",  # sum of the rewards of the episode
    "average_reward",  # mean episode_reward over the last train.avg_window episodes
    "episode_q0",  # critic's Q(s0, actor(s0)) at the episode's first observation
    "episode_steps",  # steps of the episode
    "loss_critic",  # last critic loss after the updates of the episode's iteration (nan: none yet)
    "loss_actor",  # last actor loss (nan before any)
    "frames",  # env steps collected so far (all envs)
    "updates",  # gradient updates so far
    "steps_per_second",  # env steps / wall time of the iteration (collection + updates)
    "wall_time",  # seconds since the start of the run (not reset by a resume)
    "cpu_time",  # CPU seconds of the training process since the start of the run (all threads; not reset by a resume)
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
        with writing(self.path):  # a full disk names this file
            self._fh = open(self.path, "a" if exists else "w", newline="")
            self._writer = csv.writer(self._fh)
            if not exists:
                self._writer.writerow(self.columns)
                self._fh.flush()

    def write(self, row: dict) -> None:
        with writing(self.path):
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
        # a row without every column is a torn write (the disk filled up while it was written): dropped
        keep = [r for r in body if len(r) == len(header) and int(float(r[i])) <= max_episode]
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


# ----------------------------------------------------------------------------- naming and wandb set-up
def _wandb():
    """The ``wandb`` module, imported at first use: a csv or tensorboard run (the default logger is
    csv) does not pay for its import (``python -X importtime -c "import snake_rl.train"``)."""
    import wandb

    return wandb


def hydra_job() -> Optional[dict]:
    """``{"multirun", "sweep_dir", "choices"}`` of the running Hydra job, or None outside one."""
    try:
        if not HydraConfig.initialized():
            return None
        h = HydraConfig.get()
        return {
            "multirun": h.mode == RunMode.MULTIRUN,
            "sweep_dir": str(h.sweep.dir),
            "choices": {str(k): v for k, v in h.runtime.choices.items()},
        }
    except Exception:  # a Hydra config without the runtime node (compose in tests)
        return None


def group_name(run_name: str, directory) -> str:
    """The wandb group of the runs under ``directory`` (a sweep dir, or a single run's dir):
    ``<run_name>-<parent>_<name>``, e.g. ``ablation_layers-2026-01-01_10-00-00``."""
    d = Path(directory).resolve()
    return f"{run_name}-{d.parent.name}_{d.name}"


def run_group(cfg: DictConfig, run_dir: str, job: Optional[dict]) -> str:
    """``logger.group``, else :func:`group_name` of the Hydra sweep dir (multirun) or of ``run_dir``."""
    if cfg.logger.group:
        return str(cfg.logger.group)
    return group_name(cfg.run_name, job["sweep_dir"] if job and job["multirun"] else run_dir)


def run_job_type(cfg: DictConfig, job: Optional[dict]) -> str:
    """``logger.job_type``, else the run's ablation group (Hydra choice ``ablation``), else ``train``."""
    if cfg.logger.job_type:
        return str(cfg.logger.job_type)
    return str((job or {}).get("choices", {}).get("ablation") or "train")


def flatten_config(d: Mapping, prefix: str = "") -> dict:
    """Nested config dict -> ``{"env.kind": ..., "train.episodes": ...}`` (one column per leaf)."""
    out = {}
    for k, v in d.items():
        if isinstance(v, Mapping) and v:
            out.update(flatten_config(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def wandb_mode(offline: bool) -> str:
    """``offline`` unless ``offline`` is False (then ``$WANDB_MODE`` or online); an environment
    ``WANDB_MODE=disabled`` (CI) always wins, so nothing is written then."""
    env = os.environ.get("WANDB_MODE", "")
    if env == "disabled":
        return "disabled"
    return "offline" if offline else (env or "online")


def wandb_settings():
    """Settings of every wandb run here: no console capture (tqdm and the summary stay readable)."""
    return _wandb().Settings(console="off", silent=True)


def init_wandb(
    *,
    project: str,
    group: str,
    job_type: str,
    name: str,
    save_dir: str,
    offline: bool = True,
    config: Optional[dict] = None,
    entity: Optional[str] = None,
):
    """A plain wandb run with :func:`wandb_mode` / :func:`wandb_settings` (report and render runs)."""
    os.makedirs(save_dir, exist_ok=True)
    return _wandb().init(
        project=project,
        group=group,
        job_type=job_type,
        name=name,
        dir=save_dir,
        config=config,
        entity=entity,
        mode=wandb_mode(offline),
        settings=wandb_settings(),
        reinit="create_new",
    )


# ----------------------------------------------------------------------------- the run's logger
def _finite_numbers(values: Mapping, prefix: str, skip: Iterable[str] = ()) -> dict:
    skip = set(skip)
    return {
        f"{prefix}{k}": float(v)
        for k, v in values.items()
        if k not in skip and isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    }


class RunLogger:
    """The TorchRL logger of ``cfg.logger.backend`` with one call per episode and per evaluation.

    wandb: run group :func:`run_group`, ``job_type`` :func:`run_job_type`, the config flattened
    (plus ``ablation`` and ``seed`` columns), ``define_metric("episode")`` as the step of
    ``train/*``, ``eval/*`` and ``figures/*``; mode :func:`wandb_mode`. ``resume`` by ``wandb_id``.
    """

    def __init__(self, cfg: DictConfig, run_dir: str, config: dict, wandb_id: Optional[str] = None) -> None:
        lg = cfg.logger
        self.backend, self.run_dir = lg.backend, run_dir
        self.images = bool(lg.images) and self.backend in ("wandb", "tensorboard")
        self.artifact = bool(lg.artifact) and self.backend == "wandb"
        job = hydra_job()
        self.group, self.job_type = run_group(cfg, run_dir, job), run_job_type(cfg, job)
        self.project, self.mode = lg.project, wandb_mode(bool(lg.offline))
        exp_name = f"{cfg.run_name}-seed{cfg.seed}"
        flat = {**flatten_config(config), "ablation": (job or {}).get("choices", {}).get("ablation"), "seed": cfg.seed}
        if self.backend == "csv":
            self.logger = CSVLogger(exp_name="torchrl", log_dir=os.path.join(run_dir, "logs"))
            self.logger.log_hparams(config)
        elif self.backend == "tensorboard":
            try:
                import tensorboard  # noqa: F401  (torch.utils.tensorboard needs it)
            except ImportError:
                raise ImportError(
                    "logger=tensorboard needs the tensorboard package: "
                    'pip install -e ".[dashboards]" (or pip install tensorboard)'
                ) from None
            self.logger = TensorboardLogger(exp_name=exp_name, log_dir=os.path.join(run_dir, "tensorboard"))
            # add_hparams takes scalars and strings only
            self.logger.log_hparams(
                {k: v if isinstance(v, (int, float, str, bool)) else str(v) for k, v in flat.items()}
            )
        elif self.backend == "wandb":
            # offline=False: TorchRL's offline flag would set WANDB_MODE for the whole process;
            # the mode goes to wandb.init instead (wandb_mode)
            self.logger = WandbLogger(
                exp_name=exp_name,
                offline=False,
                save_dir=run_dir,
                id=wandb_id,
                project=lg.project,
                log_env_packages=False,
                config=flat,
                group=self.group,
                job_type=self.job_type,
                tags=list(lg.tags) or None,
                entity=lg.entity,
                mode=self.mode,
                settings=wandb_settings(),
            )
            run = self.logger.experiment
            run.define_metric("episode")
            for glob in ("train/*", "eval/*", "figures/*"):
                run.define_metric(glob, step_metric="episode")
        else:
            raise ValueError(f"logger.backend must be one of ('csv', 'wandb', 'tensorboard'), got {self.backend!r}")

    @property
    def wandb_run(self):
        return self.logger.experiment if self.backend == "wandb" else None

    @property
    def wandb_id(self) -> Optional[str]:
        run = self.wandb_run
        return getattr(run, "id", None) if run is not None else None

    def info(self) -> dict:
        """Where the dashboards are (summary.json's ``logger`` entry)."""
        out = {"backend": self.backend}
        if self.backend == "wandb":
            out.update(
                group=self.group,
                job_type=self.job_type,
                project=self.project,
                id=self.wandb_id,
                mode=self.mode,
                dir=getattr(self.wandb_run, "dir", None),
            )
        elif self.backend == "tensorboard":
            out["dir"] = os.path.join(self.run_dir, "tensorboard")
        return out

    def _log(self, payload: dict, episode: int) -> None:
        if self.backend == "wandb":  # one history row, stepped by the "episode" metric
            self.logger.log_metrics({"episode": episode, **payload}, override_global_step=True)
        else:
            self.logger.log_metrics(payload, step=episode)

    def log_episode(self, row: Mapping) -> None:
        """One call per training episode: its metrics.csv row as ``train/*``."""
        self._log(_finite_numbers(row, "train/", skip=("episode", "iteration", "env_index")), int(row["episode"]))

    def log_eval(self, metrics: Mapping, episode: int, figures: Optional[Mapping[str, str]] = None) -> None:
        """One call per evaluation: ``eval/*`` scalars and (``images``) ``figures/<name>`` PNGs."""
        payload = _finite_numbers(metrics, "eval/")
        figures = figures if self.images else {}
        if self.backend == "wandb":
            payload.update({f"figures/{k}": _wandb().Image(p) for k, p in figures.items()})
            self._log(payload, episode)
            return
        self._log(payload, episode)
        if figures:  # tensorboard
            for k, p in figures.items():
                with Image.open(p) as im:
                    arr = np.asarray(im.convert("RGB"))
                self.logger.experiment.add_image(f"figures/{k}", arr, global_step=episode, dataformats="HWC")

    def log_outputs(self, paths: Sequence[str], metadata: Optional[dict] = None) -> None:
        """``artifact``: the final checkpoint and summary.json as one wandb artifact (type model)."""
        if not self.artifact or self.wandb_run is None or self.mode == "disabled":
            return
        art = _wandb().Artifact(f"outputs-{self.wandb_id}", type="model", metadata=metadata or {})
        for p in paths:
            if os.path.exists(p):
                art.add_file(p, name=os.path.relpath(p, self.run_dir))
        self.wandb_run.log_artifact(art)

    def finish(self) -> None:
        """End the run (wandb ``finish()``, so in-process sweeps do not share a run; tensorboard flush)."""
        exp = getattr(self.logger, "experiment", None)
        if self.backend == "wandb" and exp is not None:
            exp.finish()
        elif self.backend == "tensorboard" and exp is not None:
            exp.close()


# ----------------------------------------------------------------------------- the end of a run
def baseline_score(task, cfg, device, seed: int, metrics: Optional[Mapping]) -> Optional[dict]:
    """The final greedy score beside the task's classical baseline (``task.baseline_metrics``: the
    same evaluation starts or rows): ``{"metric", "learned", "baseline", "label", "higher_is_better"}``
    (with ``learned_measure`` and ``baseline_measure`` where the task's two numbers measure different
    quantities: :attr:`~snake_rl.tasks.base.Task.score_measure`), ``{"skipped": reason}`` when the
    baseline does not apply, None without a final evaluation."""
    key = task.score_key
    if not metrics or key not in metrics:
        return None
    try:
        base = task.baseline_metrics(cfg, device, seed)
    except ConfigError as exc:  # e.g. a regulator needs a fixed target
        return {"skipped": str(exc)}
    out = {
        "metric": key,
        "learned": float(metrics[key]),
        "baseline": float(base[key]),
        "label": task.baseline_name,
        "higher_is_better": bool(task.higher_is_better),
    }
    if getattr(task, "score_measure", None) != getattr(task, "baseline_measure", None):
        out["learned_measure"], out["baseline_measure"] = task.score_measure, task.baseline_measure
    return out


def _duration(seconds: float) -> str:
    m, s = divmod(float(seconds), 60.0)
    return f"{int(m)} min {s:.0f} s" if m else f"{s:.1f} s"


def _closed_loop(run_dir: str) -> Optional[str]:
    """The closed-loop comparison of ``run_dir/closed_loop.json`` (``python -m snake_rl.evaluation``), if
    any: every method's pooled mean true-tip error against the desired path, and its verdict against
    the ``pid`` (the same quantity, the same paths)."""
    path = os.path.join(str(run_dir), "closed_loop.json")
    try:
        with open(path) as f:
            methods = json.load(f)["methods"]
        pid = float(methods["pid"]["mean_error"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    parts = []
    for m, st in methods.items():
        e = float(st["mean_error"])
        verdict = "" if m == "pid" else (" better" if e < pid else " not better")
        parts.append(f"{m} {1e3 * e:.3f} mm{verdict}")
    return "mean tip error (closed_loop.json, against pid): " + ", ".join(parts)


def format_summary(summary: Mapping, run_name: str = "") -> str:
    """The end-of-run console summary: final greedy score beside the baseline, wall time, paths."""
    run_dir = summary["run_dir"]
    lines = [f"== snake_rl: {run_name or 'run'} finished, {summary['episodes']} episodes =="]
    b, ev = summary.get("baseline") or {}, summary.get("last_eval") or {}
    closed = _closed_loop(run_dir)
    if "learned" in b and "learned_measure" in b:  # two different quantities: no verdict
        lines.append(f"final greedy score  {b['metric']} {b['learned']:.6g}: {b['learned_measure']}")
        lines.append(f"baseline            {b['label']} {b['baseline']:.6g}: {b['baseline_measure']}")
        if closed:
            lines.append("closed loop         " + closed)
        else:
            lines.append(
                "comparison          open loop, of different quantities: no verdict; the closed-loop "
                f"comparison (tracking error against tracking error): python -m snake_rl.evaluation {run_dir}"
            )
    elif "learned" in b:
        better = (b["learned"] > b["baseline"]) == b["higher_is_better"]
        lines.append(
            f"final greedy score  {b['metric']} {b['learned']:.6g}, baseline ({b['label']}, same evaluation) "
            f"{b['baseline']:.6g}: {'better' if better else 'not better'}"
        )
    elif ev:
        lines.append("final evaluation    " + ", ".join(f"{k} {v:.4g}" for k, v in list(ev.items())[:4]))
    elif summary.get("evaluation"):  # a run with no simulator: no closed-loop number to compare
        lines.append("evaluation          " + summary["evaluation"])
    else:
        lines.append("final greedy score  none (no evaluation: set train.eval_at or train.eval_final)")
    if "skipped" in b:
        lines.append(f"baseline            not run: {b['skipped']}")
    if summary.get("best_episode") is not None:
        lines.append(f"best evaluation     episode {summary['best_episode']} (checkpoints/best.pt)")
    lines.append(f"wall time           {_duration(summary['wall_time'])}")
    tables = "metrics.csv, eval.csv" if os.path.exists(os.path.join(run_dir, "eval.csv")) else "metrics.csv"
    lines.append(f"outputs             {run_dir}  ({tables}, summary.json)")
    figs = summary.get("figures") or []
    if figs:
        lines.append(f"figures             {', '.join(os.path.relpath(f, run_dir) for f in figs)}")
    lines.append(f"checkpoint          {os.path.join(run_dir, 'checkpoints', 'last.pt')}")
    lg = summary.get("logger") or {}
    if lg.get("backend") == "wandb" and lg.get("mode") == "offline" and lg.get("dir"):
        run = os.path.dirname(os.path.normpath(lg["dir"]))
        lines.append(f"wandb (offline)     group {lg['group']}; upload: wandb sync {run}")
    elif lg.get("backend") == "tensorboard":
        lines.append(f"tensorboard         tensorboard --logdir {lg['dir']}")
    return "\n".join(lines)
