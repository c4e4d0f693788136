"""The training loop: :func:`train` ``(cfg, run_dir) -> summary``.

Online (default): a TorchRL :class:`~torchrl.collectors.Collector` runs ``train.num_envs``
batched envs with the exploring policy; each iteration is one full episode per env (the
collector resets every env at the start of an iteration, ``reset_at_each_iter=True``), so the
iteration boundaries are episode boundaries, where evaluations and checkpoints happen. The
transitions go to a ``TensorDictReplayBuffer`` (``LazyTensorStorage``), then
``train.updates_per_batch`` gradient updates follow (once the buffer holds ``train.warmup_frames``).

Offline (``train.offline=true``, td3bc): the replay buffer is filled once with the env kind's
data set; an episode is ``train.updates_per_episode`` updates followed by one greedy episode on
``train.num_envs`` envs, whose mean reward and Q0 make the episode's row.

Set-up, in order: the refusals (a run directory holding a run, ``resume=true`` with nothing to
resume), the task's data (:meth:`~snake_rl.tasks.base.Task.prepare`: e.g. a missing cached database
built in this process), torch's threads once (:mod:`snake_rl.training.threads`), seeds, env, agent.
Evaluations go through the task (:meth:`~snake_rl.tasks.base.Task.evaluate`); the figures logged
with one are the training figures and those it returned.

Outputs in ``run_dir``: ``metrics.csv``, ``eval.csv``, ``checkpoints/last.pt``, figures,
``summary.json``, TorchRL logger files (see :mod:`snake_rl.training.logging`).
"""

from __future__ import annotations

import json
import os
import time
from typing import Optional

import numpy as np
import torch
from omegaconf import DictConfig
from torchrl.collectors import Collector
from torchrl.data.postprocs import MultiStep
from torchrl.envs.utils import ExplorationType
from tqdm.auto import tqdm

from snake_rl.agents import make_agent
from snake_rl.config import to_container, validate
from snake_rl.errors import UserError
from snake_rl.tasks import eval_seed, get_task
from snake_rl.training import checkpoint as ckpt
from snake_rl.training.envs import generators, make_env
from snake_rl.training.logging import METRICS_COLUMNS, CsvTable, RunLogger, baseline_score, format_summary
from snake_rl.training.plots import plot_training
from snake_rl.training.state import TRANSITION_KEYS, LoopState, jsonable, make_buffer, seed_everything, transition_keys
from snake_rl.training.threads import check_threads, set_threads

NAN = float("nan")


class Trainer:
    """One run of :func:`train`; see the module docstring."""

    def __init__(self, cfg: DictConfig, run_dir: str) -> None:
        self.cfg = cfg
        self.run_dir = run_dir
        self.t = cfg.train
        self.device = torch.device(cfg.device)
        self.state = LoopState(self.t.avg_window)
        self.t0 = time.time()
        self.c0 = time.process_time()
        self.ckpt_path = ckpt.checkpoint_path(run_dir)
        self._threads_warned = False
        os.makedirs(run_dir, exist_ok=True)

    # ----------------------------------------------------------------- set-up
    def setup(self) -> Optional[dict]:
        cfg, t = self.cfg, self.t
        existing = [
            f
            for f in ("metrics.csv", os.path.join(ckpt.CHECKPOINT_DIR, ckpt.CHECKPOINT_NAME))
            if os.path.exists(os.path.join(self.run_dir, f))
        ]
        if not cfg.resume and existing:  # a new run never overwrites an old one
            raise UserError(
                f"run directory {self.run_dir} already holds a run ({', '.join(existing)}): continue it "
                "with resume=true, or choose another hydra.run.dir"
            )
        if cfg.resume and not os.path.exists(self.ckpt_path):  # refuse before anything is written
            raise UserError(
                f"resume=true: {self.ckpt_path} does not exist, so there is nothing to resume and "
                f"the run directory {self.run_dir} is left as it is; to start afresh, drop resume=true "
                "or choose another hydra.run.dir"
            )
        self.task = get_task(cfg.env.kind)
        # the data the env needs (a database build), in this process, before anything else runs
        self.task.prepare(cfg, progress=bool(t.progress))
        self.threads = set_threads(cfg.num_threads)  # once: nothing sets them again
        seed_everything(cfg.seed)
        self.T = self.task.episode_steps(cfg.env)
        # no simulator of the robot (an offline run on a robot's logs): no env, no episode in it
        simulated = not t.offline or self.task.simulated(cfg.env)
        self.env = make_env(cfg, t.num_envs, self.device, cfg.seed) if simulated else None
        self.no_simulator = None if simulated else no_simulator_note(self.run_dir)
        self.agent = make_agent(
            cfg, *self.task.agent_specs(cfg.env, self.env), self.device, dt=self.task.sample_time(cfg.env)
        )
        if self.no_simulator:
            print(f"{self.cfg.run_name}: {self.no_simulator}", flush=True)
        if t.offline:
            logged = self.task.offline_data(cfg, self.device)
            data = logged.select(*TRANSITION_KEYS, strict=False)
            self.logged_starts = episode_starts(logged)
            self.rb = make_buffer(cfg, self.device, capacity=data.shape[0])
            self.rb.extend(data)
            self.collector, self.multistep = None, None
        else:
            self.rb = make_buffer(cfg, self.device)
            n_steps = int(cfg.agent.n_steps)
            # n-step returns on each collected episode (an iteration is whole episodes, so no
            # look-ahead crosses an iteration); the reward logs read the batch before it
            self.multistep = MultiStep(gamma=float(cfg.agent.gamma), n_steps=n_steps) if n_steps > 1 else None
            self.transition_keys = transition_keys(n_steps)
            self.collector = Collector(
                self.env,
                self.agent.policy,
                frames_per_batch=t.num_envs * self.T,
                total_frames=-1,
                reset_at_each_iter=True,
                device=self.device,
                exploration_type=ExplorationType.RANDOM,
            )
        if t.init_from and not cfg.resume:  # a warm start from another run's networks
            path = ckpt.checkpoint_path(str(t.init_from))
            ckpt.init_weights(self.agent, ckpt.load(path, kind="last"), path)
        resumed = None
        if cfg.resume:
            resumed = ckpt.load(self.ckpt_path, kind="last")
            ckpt.check_resume(resumed, to_container(cfg), self.agent, self.ckpt_path)
            self._restore(resumed)
        self.metrics = CsvTable(os.path.join(self.run_dir, "metrics.csv"), METRICS_COLUMNS)
        self.eval_table: Optional[CsvTable] = None
        eval_path = os.path.join(self.run_dir, "eval.csv")
        if resumed is not None:
            self.metrics.truncate(self.state.episodes)
            CsvTable(eval_path, ["episode"]).truncate(self.state.episodes)
        self.metrics.open(append=resumed is not None)
        self._eval_path, self._eval_append = eval_path, resumed is not None
        self.config_dict = to_container(cfg)
        self.logger = RunLogger(cfg, self.run_dir, self.config_dict, wandb_id=self.state.wandb_id)
        self.state.wandb_id = self.logger.wandb_id
        return resumed

    def _restore(self, state: dict) -> None:
        self.agent.load_state_dict(state["agent"])
        if state.get("buffer") is not None:
            ckpt.load_buffer_state(self.rb, state["buffer"])
        self.state.load_state_dict(state["loop"])
        # after the collector's construction-time reset, so the next iteration's reset draws the
        # same initial states as the uninterrupted run's
        ckpt.set_rng_state(state["rng"], generators(self.env))

    def _checkpoint(self) -> None:
        self.state.last_ckpt_episode = self.state.episodes
        loop = self.state.state_dict()
        loop["wall_offset"] = self._wall()  # a resumed run's clocks continue from here
        loop["cpu_offset"] = self._cpu()
        ckpt.save(
            self.ckpt_path,
            "last",
            self.config_dict,
            self.agent,
            buffer=None if self.t.offline else ckpt.buffer_state(self.rb),
            rng=ckpt.rng_state(generators(self.env)),
            loop=loop,
        )

    def _wall(self) -> float:
        return self.state.wall_offset + (time.time() - self.t0)

    def _cpu(self) -> float:
        """CPU seconds of this process since the run's start (all its threads; continues on resume)."""
        return self.state.cpu_offset + (time.process_time() - self.c0)

    # ----------------------------------------------------------------- evaluation
    def _maybe_evaluate(self, final: bool = False) -> None:
        st = self.state
        if self.env is None:  # no simulator to evaluate in (the offline evaluation scores the run)
            return
        due = [e for e in self.t.eval_at if e <= st.episodes and e not in st.evals_done]
        if final and self.t.eval_final and st.episodes not in st.evals_done and not due:
            due = [st.episodes]
        if not due:
            return
        evaluation = self.task.evaluate(
            self.agent.actor, self.cfg, self.device, eval_seed(self.cfg), episode=st.episodes, run_dir=self.run_dir
        )
        self._check_threads(f"{self.task.name}'s evaluation")
        metrics = dict(evaluation)
        if self.eval_table is None:
            self.eval_table = CsvTable(self._eval_path, ["episode", "requested", *metrics])
            self.eval_table.open(append=self._eval_append)
        for e in due:
            self.eval_table.write({"episode": st.episodes, "requested": e, **metrics})
            st.evals_done.append(e)
        self.logger.log_eval(metrics, st.episodes, self._eval_figures(evaluation) if self.logger.images else None)
        self.last_eval = metrics
        self._maybe_keep_best(metrics)

    def _eval_figures(self, evaluation) -> dict:
        """``{name: png}`` to log at an evaluation (``train.plots``): the training figures, redrawn
        now, and the figures the evaluation returned (``Evaluation.figures``, e.g. ``fig12_row0``)."""
        if not self.t.plots:
            return {}
        out = {
            os.path.splitext(os.path.basename(p))[0]: p for p in plot_training(self.run_dir, title=self.cfg.run_name)
        }
        out.update(getattr(evaluation, "figures", {}))
        return out

    def _check_threads(self, what: str) -> None:
        """Warn once per run when ``what`` changed torch's thread count (:func:`check_threads`)."""
        if not self._threads_warned and not check_threads(self.threads, what):
            self._threads_warned = True

    def _maybe_keep_best(self, metrics: dict) -> None:
        """``train.keep_best``: the agent to ``checkpoints/best.pt`` when this evaluation is the best."""
        st = self.state
        score = self.task.score(metrics) if self.t.keep_best else None
        if score is None or (st.best_score is not None and score <= st.best_score):
            return
        st.best_score, st.best_episode = score, st.episodes
        ckpt.save(
            ckpt.best_checkpoint_path(self.run_dir),
            "best",
            self.config_dict,
            self.agent,
            episode=st.episodes,
            metrics=dict(metrics),
            score=score,
        )

    def _due_checkpoint(self) -> bool:
        k = self.t.checkpoint_every
        return k > 0 and self.state.episodes // k > self.state.last_ckpt_episode // k

    # ----------------------------------------------------------------- rows
    def _take_rows(self, rows: list[dict]) -> tuple[list[dict], Optional[int]]:
        """The rows that fit the episode budget and the stop rule, and the end step of the last one
        when the run stops inside this batch (else None)."""
        left = self.t.episodes - self.state.episodes
        taken: list[dict] = []
        stop = False
        for row in rows:
            if len(taken) >= left:
                break
            taken.append(row)
            if self.t.stop_reward is not None and row["episode_reward"] >= self.t.stop_reward:
                stop = True
                break
        stop = stop or len(taken) >= left
        return taken, (taken[-1].get("end_step") if stop and taken else None)

    def _write_rows(self, rows: list[dict], sps: float) -> None:
        st = self.state
        losses = self.agent.last_losses
        for row in rows:
            row.pop("end_step", None)
            st.episodes += 1
            st.rewards.append(row["episode_reward"])
            row.update(
                episode=st.episodes,
                iteration=st.iteration,
                average_reward=float(np.mean(st.rewards)),
                loss_critic=losses.get("loss_critic", NAN),
                loss_actor=losses.get("loss_actor", NAN),
                frames=st.frames,
                updates=self.agent.n_updates,
                steps_per_second=sps,
                wall_time=self._wall(),
                cpu_time=self._cpu(),
            )
            self.metrics.write(row)
            self.logger.log_episode(row)
            if self.t.stop_reward is not None and row["episode_reward"] >= self.t.stop_reward:
                st.stopped_by_reward = True

    def _episode_rows(self, batch) -> list[dict]:
        """One dict per episode completed in ``batch`` ([B, T]), ordered by end step then env."""
        done = batch.get(("next", "done")).squeeze(-1)
        is_init = batch.get("is_init").squeeze(-1)
        q_all = self.agent.q_value(batch)  # [B, T] Q(s, actor(s)) at every observation
        ep_reward = batch.get(("next", "episode_reward")).squeeze(-1)
        B, T = done.shape
        t_idx = torch.arange(T, device=done.device).expand(B, T)
        start = torch.cummax(torch.where(is_init, t_idx, torch.zeros_like(t_idx)), dim=1).values
        rows = []
        for t, b in sorted((int(t), int(b)) for b, t in done.nonzero().tolist()):
            s = int(start[b, t])
            rows.append(
                {
                    "end_step": t,
                    "env_index": b,
                    "episode_reward": float(ep_reward[b, t]),
                    "episode_q0": float(q_all[b, s]),
                    "episode_steps": t - s + 1,
                }
            )
        return rows

    def _progress_error(self, batch) -> float:
        if batch is None:
            return NAN
        nxt = batch.get("next")
        if "error" in nxt.keys():
            return float(nxt.get("error").float().mean())
        if "q" in nxt.keys():
            return float(nxt.get("q")[:, -1].norm(dim=-1).mean())
        return NAN

    # ----------------------------------------------------------------- loops
    def _online_iteration(self, iterator) -> tuple[float, object]:
        tic = time.time()
        batch = next(iterator)
        # the budget (or the stop reward) reached inside the batch: keep the steps up to that
        # episode's end, as if collection had stopped there
        rows, cut = self._take_rows(self._episode_rows(batch))
        if cut is not None:
            batch = batch[:, : cut + 1]
        self.learn_from(batch)
        sps = batch.numel() / max(time.time() - tic, 1e-9)
        self._write_rows(rows, sps)
        return sps, batch

    def learn_from(self, batch) -> None:
        """One online iteration's learning from a collected ``batch``: store its transitions, anneal
        the exploration by its frames, update after the warm-up, refresh the collector's policy."""
        stored = batch if self.multistep is None else self.multistep(batch)
        self.rb.extend(stored.select(*self.transition_keys).reshape(-1))
        frames = batch.numel()
        self.state.frames += frames
        if self.agent.exploration is not None:
            self.agent.exploration.step(frames)
        if len(self.rb) >= max(self.t.warmup_frames, self.cfg.agent.batch_size):
            self.agent.update_from(self.rb, self.t.updates_per_batch)
        self.collector.update_policy_weights_()

    def _offline_iteration(self) -> tuple[float, object]:
        tic = time.time()
        self.agent.update_from(self.rb, self.t.updates_per_episode)
        if self.env is None:  # no simulator: no greedy episode; Q0 at the logged episodes' starts
            row = {"env_index": -1, "episode_reward": NAN, "episode_q0": NAN, "episode_steps": NAN}
            if self.logged_starts is not None:
                row["episode_q0"] = float(self.agent.q_value(self.logged_starts).mean())
            self._write_rows([row], 0.0)
            return 0.0, None
        td, reward, mask = self.task.greedy_episodes(self.env, self.agent.actor, self.T)
        q0 = self.agent.q_value(td[:, 0])
        frames = int(mask.sum())
        self.state.frames += frames
        row = {
            "env_index": -1,
            "episode_reward": float(reward.mean()),
            "episode_q0": float(q0.mean()),
            "episode_steps": float(mask.sum(1).to(torch.float64).mean()),
        }
        self._write_rows([row], frames / max(time.time() - tic, 1e-9))
        return frames / max(time.time() - tic, 1e-9), td

    def run(self) -> dict:
        resumed = self.setup()
        st, t = self.state, self.t
        bar = tqdm(
            total=t.episodes,
            initial=min(st.episodes, t.episodes),
            disable=not t.progress,
            desc=self.cfg.run_name,
            unit="ep",
            dynamic_ncols=True,
        )
        self.last_eval = None
        killed = False
        try:
            self._maybe_evaluate()
            iterator = iter(self.collector) if self.collector is not None else None
            while st.episodes < t.episodes and not st.stopped_by_reward:
                st.iteration += 1
                before = st.episodes
                self.agent.set_progress(st.episodes / t.episodes)
                if iterator is not None:
                    sps, batch = self._online_iteration(iterator)
                else:
                    sps, batch = self._offline_iteration()
                bar.update(min(st.episodes, t.episodes) - min(before, t.episodes))
                bar.set_postfix(
                    reward=f"{st.rewards[-1]:.3g}",
                    avg=f"{np.mean(st.rewards):.3g}",
                    error=f"{self._progress_error(batch):.3g}",
                )
                self._maybe_evaluate()
                if self._due_checkpoint():
                    self._checkpoint()
                if t.stop_after_episodes is not None and st.episodes >= t.stop_after_episodes:
                    killed = True
                    break
            if not killed:
                self._maybe_evaluate(final=True)
                self._checkpoint()
            bar.close()
            summary = self._summary(resumed, killed)
            if not killed:
                self._write_outputs(summary)
        finally:
            bar.close()
            self.metrics.close()
            if self.eval_table is not None:
                self.eval_table.close()
            if self.collector is not None:
                self.collector.shutdown()
            self.logger.finish()
        return summary

    def _summary(self, resumed: Optional[dict], killed: bool) -> dict:
        st = self.state
        return {
            "run_dir": self.run_dir,
            "episodes": st.episodes,
            "iterations": st.iteration,
            "frames": st.frames,
            "updates": self.agent.n_updates,
            "stopped_by_reward": st.stopped_by_reward,
            "killed": killed,
            "resumed_from_episode": None if resumed is None else resumed["loop"]["episodes"],
            "final_average_reward": float(np.mean(st.rewards)) if st.rewards else NAN,
            "last_eval": self.last_eval,
            "best_episode": st.best_episode,
            "wall_time": self._wall(),
            "logger": self.logger.info(),
            **({"evaluation": self.no_simulator} if self.no_simulator else {}),
        }

    def _write_outputs(self, summary: dict) -> None:
        """The end of a finished run: figures, the baseline, summary.json, the wandb artifact, the console summary."""
        if self.t.plots:
            summary["figures"] = plot_training(self.run_dir, title=self.cfg.run_name)
        if self.cfg.logger.summary:
            summary["baseline"] = baseline_score(self.task, self.cfg, self.device, eval_seed(self.cfg), self.last_eval)
            self._check_threads(f"{self.task.name}'s baseline evaluation")
        path = os.path.join(self.run_dir, "summary.json")
        with open(path + ".tmp", "w") as fh:
            json.dump(jsonable(summary), fh, indent=2)
        os.replace(path + ".tmp", path)
        outputs = [self.ckpt_path, ckpt.best_checkpoint_path(self.run_dir), path]
        self.logger.log_outputs(
            outputs, metadata=jsonable({"episodes": summary["episodes"], "last_eval": self.last_eval})
        )
        if self.cfg.logger.summary:
            print(format_summary(summary, self.cfg.run_name), flush=True)


def no_simulator_note(run_dir: str) -> str:
    """The one line of a run with no simulator (:meth:`~snake_rl.tasks.base.Task.simulated`): what it skips, and its evaluation."""
    return (
        "no simulator of the robot (env.database was imported from its logs, with no robot model): no monitoring "
        "episodes, no closed-loop evaluation, no comparison with the logged controller; its evaluation is the "
        f"replay on the log's held-out rows: python -m snake_rl.evaluation.offline {run_dir}"
    )


def episode_starts(logged):
    """The logged transitions at their episode's first sample (``sample_index`` 0), or None without that key."""
    if "sample_index" not in logged.keys():
        return None
    starts = logged[logged.get("sample_index") == 0]
    return starts if starts.shape[0] else None


def train(cfg: DictConfig, run_dir: str) -> dict:
    """Validate ``cfg`` and run the training it describes in ``run_dir``; returns the summary."""
    validate(cfg)
    os.makedirs(run_dir, exist_ok=True)
    return Trainer(cfg, run_dir).run()
