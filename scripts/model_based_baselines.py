"""Tune and score every classical peer of the model-based task, and run the optimal-control bound.

    python scripts/model_based_baselines.py [--tune] [--runs RUN_DIR ...] [--bound-selection 64]
        [--bound-test 256] [--mpc-selection 64] [--mpc-test 256] [--out DIR] [ENV OVERRIDES ...]

The task is ``+experiment=model_based`` (plus Hydra overrides such as ``env.tau_max=2``). Every
search reads the **selection** start set only (:func:`snake_rl.evaluation.start_sets.tuning_set`);
the **test** set is read only to score what the searches chose:

- PD + gravity: a 6 x 6 log grid over one (kp, kd), then Nelder-Mead over log gains per axis
  group (kp, kd of the yaw joints and of the pitch joints) from the grid's best;
- PID + gravity: Nelder-Mead over log (kp, kd, ki) from the tuned PD's mean gains and ki 1;
- computed torque: a 5 x 5 log grid over (kp, kd), then Nelder-Mead from its best;
- LQR: the discrete infinite-horizon LQR of the gravity-compensated arm linearised at q = 0,
  Q = diag(w_q, w_qd) of the task's reward, R = rho I / tau_max^2 (Bryson's rule for the torque
  bound, rho the trade-off), rho the best of a log grid; saturating at tau_max;
- MPC: receding-horizon direct shooting on the exact model (``--mpc-horizon`` steps, at most
  ``--mpc-iterations`` L-BFGS iterations per control step, the LQR's cost-to-go as terminal cost),
  not tuned, on the first ``--mpc-selection`` / ``--mpc-test`` starts of each set;
- the bound: per start, L-BFGS over the 200 x 4 open-loop torques ``tau_max tanh(u)`` through the
  exact model's step (:mod:`snake_rl.controllers.optimal`), started from the LQR's torques,
  replayed through the env, on the first ``--bound-selection`` / ``--bound-test`` starts.
  ``--reuse`` keeps DIR/baselines.json's peers, MPC and bound and scores ``--runs`` beside them.

``--tune`` runs the searches and writes the gains to ``--preset`` (default
``snake_rl/controllers/tuned_model_based.py``, the module the nominal task's peers are read from
without ``--tune``) with this command; a variant (overrides given) writes its preset beside the
JSON. ``--runs`` scores trained runs' last actors the same way (mean ± std over the runs). Writes
``DIR/baselines.json`` and ``DIR/baselines.md``: method | tuned how | selection set | test set |
gap to the bound ``(R_bound - R) / |R_bound|`` on the bound's starts.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import itertools
import json
import math
import pprint
import shlex
import sys
import time
from pathlib import Path
from typing import Callable, Optional

import numpy as np
import torch
from omegaconf import OmegaConf
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torchrl.envs import InitTracker, TransformedEnv
from tqdm import tqdm

from snake_rl import atomic
from snake_rl.cli.runs import load_run
from snake_rl.config import compose
from snake_rl.controllers.optimal import (
    ArmRollout,
    LQRGravity,
    MPCRegulator,
    OpenLoopPolicy,
    dlqr,
    linearise_gravity_compensated,
    optimise_torques,
)
from snake_rl.controllers.regulators import axis_group_gains
from snake_rl.envs.config import SnakeArmConfig
from snake_rl.evaluation.regulation import PlantCondition
from snake_rl.evaluation.rollouts import greedy_rollout
from snake_rl.evaluation.start_sets import start_set, start_set_spec, tuning_set
from snake_rl.tasks import TASKS
from snake_rl.tasks.snake_arm import computed_torque_policy, pd_gravity_policy, pid_gravity_policy
from snake_rl.tasks.spec import env_options

TASK = TASKS["snake_arm"]
DEFAULT_PRESET = Path(__file__).resolve().parents[1] / "snake_rl" / "controllers" / "tuned_model_based.py"
PRESET_MODULE = "snake_rl.controllers.tuned_model_based"
#: The searches' ranges and sizes (gains in N m/rad, N m s/rad, N m/(rad s); computed torque in 1/s^2, 1/s).
PD_GRID = {"kp": (2.0, 40.0, 4), "kd": (0.5, 10.0, 4)}
CT_GRID = {"kp": (9.0, 100.0, 3), "kd": (3.0, 20.0, 3)}
LQR_RHO = (1e-3, 1e-2, 1e-1, 1.0, 10.0)
NM_EVALS = {"pd": 20, "pd_axes": 20, "pid": 20, "ct": 15}
#: The searches score on the selection set's first starts (a prefix: half the cost of the whole set).
TUNING_STARTS = 128
MPC = "mpc (exact model)"
#: MPC on the simulated arm's own model where it differs from the nominal one (``--informed-mpc``).
MPC_INFORMED = "mpc (the plant's model: it knows the payload)"


# ----------------------------------------------------------------------------- scoring
def set_config(cfg, n: int):
    c = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    c.train.eval_envs = int(n)
    return c


def score(policy, cfg, set_name: str, n: Optional[int] = None) -> dict:
    """The evaluator's metrics of ``policy`` on the first ``n`` starts (default all) of a start set."""
    spec = start_set_spec(set_name)
    n = spec.take(n)
    return {**TASK.evaluate(policy, set_config(cfg, n), torch.device("cpu"), spec.seed), "n": n}


def tuning_score(policy, cfg, n: int = TUNING_STARTS) -> float:
    """The search objective: the mean episode reward on the first ``n`` selection starts (never the test set)."""
    spec = tuning_set("selection")
    return score(policy, cfg, spec.name, min(n, spec.size))["eval_reward"]


def rollout_torques(policy, cfg, set_name: str, n: int) -> np.ndarray:
    """The applied torques ``(n, T, 2N)`` of ``policy`` from the first ``n`` starts of a set."""
    spec = start_set_spec(set_name)
    c = set_config(cfg, n)
    env = TransformedEnv(TASK.make_env(c.env, n, "cpu", spec.seed), InitTracker())
    td = greedy_rollout(env, policy, TASK.episode_steps(c.env))
    return td.get("action").to(torch.float64).numpy()


# ----------------------------------------------------------------------------- the nominal model
#: The env options that scale the simulated arm's links against the controllers' nominal model.
SCALE_RANGES = ("mass_scale_range", "length_scale_range")


def arm_config(env_cfg) -> SnakeArmConfig:
    """The validated :class:`SnakeArmConfig` of ``env_cfg`` (what its env would hold), without an env."""
    return SnakeArmConfig(**env_options(env_cfg))


def scale_range(env_config, key: str) -> tuple[np.ndarray, np.ndarray]:
    """``env_config.<key>``'s (low, high), one value per link."""
    return tuple(np.broadcast_to(np.asarray(v, dtype=float), (env_config.n_links,)) for v in getattr(env_config, key))


def plant_is_random(env_config) -> bool:
    """Whether masses or lengths are drawn per episode (a range with low < high)."""
    return any(not np.array_equal(*scale_range(env_config, key)) for key in SCALE_RANGES)


def plant_params(env_config):
    """The :class:`~snake_rl.dynamics.SnakeParams` of the plant ``env_config`` simulates: its own
    params with a fixed mass and length scale applied (a payload the controllers do not know); a
    scale drawn per episode (a range lo < hi) has no per-start model, so it is refused."""
    for key in SCALE_RANGES:
        lo, hi = scale_range(env_config, key)
        if not np.array_equal(lo, hi):
            raise ValueError(f"the bound needs a fixed plant: env.{key} must have low == high, got {[lo, hi]}")
    p = env_config.params()
    ms, ls = (scale_range(env_config, key)[0] for key in SCALE_RANGES)
    return dataclasses.replace(
        p,
        link_mass=[float(m * s) for m, s in zip(p.masses, ms)],
        link_length=[float(a * s) for a, s in zip(p.lengths, ls)],
    )


class Nominal:
    """The controllers' nominal model of ``cfg.env`` (dynamics, target, torque bound, exact step)
    and the plant's exact step (``plant_rollout``: the bound's model; the nominal one unless the
    variant scales masses or lengths, e.g. a payload)."""

    def __init__(self, cfg) -> None:
        env = TASK.make_env(PlantCondition("nominal").apply(cfg).env, 1, seed=0)
        self.dynamics = env.core.base_dynamics
        self.q_target = env.core.q_target[0].clone()
        self.tau_max = env.action_spec_unbatched.high.clone()
        conf = env.config
        self.n_links, self.w_q, self.w_qd = conf.n_links, conf.w_q, conf.w_qd
        self.rollout = ArmRollout(conf.params(), conf.dt, conf.substeps)
        plant = arm_config(cfg.env)
        self.plant_is_nominal = not plant.randomizes_model
        self.plant_rollout = self.rollout if self.plant_is_nominal else None
        if not self.plant_is_nominal and not plant_is_random(plant):
            self.plant_rollout = ArmRollout(plant_params(plant), conf.dt, conf.substeps)

    def module(self, m, keys=("q", "qd")) -> TensorDictModule:
        return TensorDictModule(m, in_keys=list(keys), out_keys=["action"])

    def lqr_gain(self, rho: float):
        A, B = linearise_gravity_compensated(self.dynamics, self.rollout, self.q_target.double().numpy())
        n = B.shape[1]
        Q = np.diag([self.w_q] * n + [self.w_qd] * n)
        R = rho * np.diag(1.0 / self.tau_max.double().numpy() ** 2)
        return dlqr(A, B, Q, R)

    def lqr(self, rho: float) -> TensorDictModule:
        K, _ = self.lqr_gain(rho)
        return self.module(LQRGravity(self.dynamics, self.q_target, self.tau_max, K))

    def mpc(self, rho: float, horizon: int, iterations: int) -> TensorDictModule:
        K, P = self.lqr_gain(rho)
        m = MPCRegulator(
            self.rollout,
            self.q_target,
            self.tau_max,
            self.w_q,
            self.w_qd,
            P,
            horizon,
            iterations,
            lambda q: self.dynamics.gravity(q.to(self.tau_max.dtype)),
            K,
        )
        return self.module(m, ("q", "qd", "is_init"))

    def open_loop(self, torques) -> TensorDictModule:
        return self.module(OpenLoopPolicy(torch.as_tensor(torques, dtype=self.tau_max.dtype)), ("q", "is_init"))


# ----------------------------------------------------------------------------- searches
def log_grid(lo: float, hi: float, n: int) -> list[float]:
    return [float(v) for v in np.geomspace(lo, hi, n)]


def nelder_mead(f: Callable, z0: list[float], steps: list[float], max_evals: int, bar) -> tuple[list[float], float]:
    """scipy's Nelder-Mead maximising ``f(z)`` from ``z0``, its first simplex ``z0 + steps_i e_i``."""
    from scipy.optimize import minimize

    def neg(z):
        bar.update(1)
        return -f([float(v) for v in z])

    z0 = np.asarray(z0, dtype=np.float64)
    simplex = np.vstack([z0] + [z0 + s * e for s, e in zip(steps, np.eye(len(z0)))])
    res = minimize(
        neg, z0, method="Nelder-Mead", options={"maxfev": int(max_evals), "initial_simplex": simplex, "xatol": 1e-3}
    )
    return [float(v) for v in res.x], -float(res.fun)


def tune(cfg, nominal: Nominal, starts: int = TUNING_STARTS) -> dict:
    """Every search, on the selection set (its first ``starts``); returns the preset dict."""
    n = nominal.n_links

    def objective(policy, cfg):  # the searches' objective: the first ``starts`` selection starts
        return tuning_score(policy, cfg, starts)

    total = (
        PD_GRID["kp"][2] * PD_GRID["kd"][2]
        + CT_GRID["kp"][2] * CT_GRID["kd"][2]
        + len(LQR_RHO)
        + sum(NM_EVALS.values())
        + 12
    )
    bar = tqdm(total=total, desc="tuning on the selection set", unit="eval")
    out: dict = {}
    on = f"the first {starts} selection starts"

    def grid(make, spec):
        best = (-math.inf, None)
        for kp, kd in itertools.product(log_grid(*spec["kp"]), log_grid(*spec["kd"])):
            r = objective(make(kp, kd), cfg)
            bar.update(1)
            best = max(best, (r, (kp, kd)), key=lambda t: t[0])
        return best

    def log_search(make, kp, kd, step, evals):
        """Nelder-Mead over (log kp, log kd) from a grid's best pair: ``(z, reward)``."""
        return nelder_mead(
            lambda z: objective(make(math.exp(z[0]), math.exp(z[1])), cfg),
            [math.log(kp), math.log(kd)],
            [step, step],
            evals,
            bar,
        )

    # PD + gravity: grid on one (kp, kd), Nelder-Mead on its log, then on the log gains per axis group
    pd_pair = lambda a, b: pd_gravity_policy(cfg, a, b)  # noqa: E731
    r_grid, (kp, kd) = grid(pd_pair, PD_GRID)
    z, r1 = log_search(pd_pair, kp, kd, 0.4, NM_EVALS["pd"])
    pd_policy = lambda g: pd_gravity_policy(  # noqa: E731
        cfg, axis_group_gains(g[0], g[1], n), axis_group_gains(g[2], g[3], n)
    )
    z4, r = nelder_mead(
        lambda z: objective(pd_policy(np.exp(z)), cfg), [z[0], z[0], z[1], z[1]], [0.2] * 4, NM_EVALS["pd_axes"], bar
    )
    g = [float(v) for v in np.exp(z4)]
    if r1 > r:  # the per-axis search found nothing better: one gain pair
        g, r = [math.exp(z[0])] * 2 + [math.exp(z[1])] * 2, r1
    out["pd_gravity"] = {
        "kp_yaw": g[0],
        "kp_pitch": g[1],
        "kd_yaw": g[2],
        "kd_pitch": g[3],
        "search_reward": r,
        "grid_best": {"kp": kp, "kd": kd, "search_reward": r_grid},
        "how": f"{PD_GRID['kp'][2]}x{PD_GRID['kd'][2]} log grid, Nelder-Mead on (kp, kd) ({NM_EVALS['pd']} "
        f"evaluations), then per axis group ({NM_EVALS['pd_axes']}), on {on}",
    }
    # PID + gravity from the tuned PD's mean gains: Nelder-Mead on (log kp, log kd, ki), ki = |z|
    start = [math.log(0.5 * (g[0] + g[1])), math.log(0.5 * (g[2] + g[3])), 0.2]
    zi, ri = nelder_mead(
        lambda z: objective(pid_gravity_policy(cfg, math.exp(z[0]), math.exp(z[1]), abs(z[2])), cfg),
        start,
        [0.2, 0.2, 0.5],
        NM_EVALS["pid"],
        bar,
    )
    out["pid_gravity"] = {
        "kp": math.exp(zi[0]),
        "kd": math.exp(zi[1]),
        "ki": abs(zi[2]),
        "search_reward": ri,
        "how": f"Nelder-Mead over (log kp, log kd, ki) ({NM_EVALS['pid']} evaluations) from the tuned PD and ki 0.2, "
        f"on {on}",
    }
    # computed torque
    ct_pair = lambda a, b: computed_torque_policy(cfg, a, b)  # noqa: E731
    r_ct, (kp, kd) = grid(ct_pair, CT_GRID)
    zc, rc = log_search(ct_pair, kp, kd, 0.3, NM_EVALS["ct"])
    gc = [math.exp(v) for v in zc]
    if r_ct > rc:
        gc, rc = [kp, kd], r_ct
    out["computed_torque"] = {
        "kp": gc[0],
        "kd": gc[1],
        "search_reward": rc,
        "how": f"{CT_GRID['kp'][2]}x{CT_GRID['kd'][2]} log grid, then Nelder-Mead on the log gains "
        f"({NM_EVALS['ct']} evaluations), on {on}",
    }
    # LQR: the trade-off rho of R = rho I / tau_max^2
    best = (-math.inf, None)
    for rho in LQR_RHO:
        try:
            r = objective(nominal.lqr(rho), cfg)
        except RuntimeError:  # no stabilising Riccati solution
            r = -math.inf
        bar.update(1)
        best = max(best, (r, rho), key=lambda t: t[0])
    out["lqr"] = {
        "rho": best[1],
        "search_reward": best[0],
        "how": f"Q = diag(w_q, w_qd), R = rho I / tau_max^2, rho the best of {list(LQR_RHO)} on {on}",
    }
    bar.close()
    return out


def write_preset(path: Path, gains: dict, command: str) -> None:
    text = (
        '"""Gains of the model-based task\'s classical peers, tuned on the selection start set '
        "(``snake_rl.evaluation.start_sets``).\n\nGenerated by ``"
        + command
        + '``; do not edit by hand.\n"""\n\nTUNED = '
        + pprint.pformat(gains, width=110, sort_dicts=True)
        + "\n"
    )
    atomic.write_text(path, text)


def load_preset(path: Path) -> dict:
    if path == DEFAULT_PRESET:
        return importlib.import_module(PRESET_MODULE).TUNED
    ns: dict = {}
    exec(compile(path.read_text(), str(path), "exec"), ns)  # a preset written by write_preset
    return ns["TUNED"]


# ----------------------------------------------------------------------------- the table
def peer_policies(cfg, nominal: Nominal, gains: dict) -> dict:
    n = nominal.n_links
    pd, pid, ct = gains["pd_gravity"], gains["pid_gravity"], gains["computed_torque"]
    return {
        "pd_gravity (default gains)": pd_gravity_policy(cfg),
        "pd_gravity": pd_gravity_policy(
            cfg, axis_group_gains(pd["kp_yaw"], pd["kp_pitch"], n), axis_group_gains(pd["kd_yaw"], pd["kd_pitch"], n)
        ),
        "pid_gravity": pid_gravity_policy(cfg, pid["kp"], pid["kd"], pid["ki"]),
        "computed_torque": computed_torque_policy(cfg, ct["kp"], ct["kd"]),
        "lqr": nominal.lqr(gains["lqr"]["rho"]),
    }


def fmt(m: dict, size: int) -> str:
    """``mean (starts: ± std)``, learners ``mean ± std over seeds``; a prefix of the set names its size."""
    part = f" ± {m['eval_reward_seed_std']:.2f}" if "seeds" in m else ""
    first = f", first {m['n']}" if m.get("n", size) != size else ""
    return f"{m['eval_reward']:.2f}{part} (starts: ± {m['eval_reward_std']:.1f}{first})"


def gap(r: float, bound: float) -> float:
    return (bound - r) / abs(bound)


def markdown(result: dict) -> str:
    b = result["bound"]
    head = (
        f"Model-based task `{' '.join(result['overrides']) or '+experiment=model_based'}`: selection set "
        f"(seed {result['sets']['selection'][0]}, {result['sets']['selection'][1]} starts), test set (seed "
        f"{result['sets']['test'][0]}, {result['sets']['test'][1]} starts); mean episode reward (higher is better), "
        "± the std over starts, for learners mean ± std over seeds. Gap to the bound "
        f"(R_bound - R) / |R_bound| on the bound's starts: the first {b['n_selection']} selection and "
        f"first {b['n_test']} test starts (bound "
        + " / ".join(f"{b[s]['eval_reward']:.2f}" if s in b else "not run" for s in ("selection", "test"))
        + ").\n\n"
    )
    lines = [
        "| method | tuned how | selection set | test set | final abs(q) test (rad) | settled test | "
        "gap to bound, selection | gap to bound, test |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, row in result["methods"].items():
        if name == MPC and not result.get("plant_is_nominal", True):
            name = "mpc (the nominal model: the plant differs)"
        sel = row.get("selection") or row.get("selection_bound_starts")
        test = row.get("test") or row.get("test_bound_starts")
        size = {k: v[1] for k, v in result["sets"].items()}
        cells = [
            name,
            row["how"],
            fmt(sel, size["selection"]) if sel else "-",
            fmt(test, size["test"]) if test else "-",
            f"{test['final_q']:.4f}" if test else "-",
            f"{test['settled_frac']:.3f}" if test else "-",
            f"{100 * row['gap_selection']:.2f} %" if "gap_selection" in row else "-",
            f"{100 * row['gap_test']:.2f} %" if "gap_test" in row else "-",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    notes = result.get("ties", [])
    return head + "\n".join(lines) + "\n" + ("\n" + "\n".join(f"- {t}" for t in notes) + "\n" if notes else "")


def ties(result: dict) -> list[str]:
    """'tie' where a learner's mean ± std over seeds holds a peer's test reward (deterministic)."""
    out = []
    methods = result["methods"]
    for name, row in methods.items():
        if "seeds" not in (row.get("test") or {}):
            continue
        for other, o in methods.items():
            t = o.get("test") or o.get("test_bound_starts")
            if other == name or not t or "seeds" in t:
                continue
            # the same starts: the whole test set, else the bound's (a peer run on a prefix)
            key, on = ("test", "test set") if t.get("n") == row["test"].get("n") else ("test_bound_starts", None)
            if key not in row or key not in o:
                continue
            t = o[key]
            on = on or f"first {t['n']} test starts"
            m, s = row[key]["eval_reward"], row[key]["eval_reward_seed_std"]
            r = t["eval_reward"]
            verdict = "tie" if m - s <= r <= m + s else ("learner better" if m - s > r else f"{other} better")
            out.append(f"{on}: {name} {m:.2f} ± {s:.2f} against {other} {r:.2f}: {verdict}")
    return out


# ----------------------------------------------------------------------------- main
def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("overrides", nargs="*", help="Hydra overrides of +experiment=model_based (a variant)")
    p.add_argument("--tune", action="store_true", help="run the searches (else read the gains from --preset)")
    p.add_argument("--preset", type=Path, default=None, help=f"gains module (default {DEFAULT_PRESET.name})")
    p.add_argument(
        "--tuning-starts",
        type=int,
        default=TUNING_STARTS,
        help=f"the searches score on the first N selection starts (default {TUNING_STARTS})",
    )
    p.add_argument("--runs", type=Path, nargs="*", default=[], help="trained runs to score (their last actors)")
    p.add_argument("--bound-selection", type=int, default=32, help="the bound's selection starts (first N)")
    p.add_argument("--bound-test", type=int, default=64, help="the bound's test starts (first N)")
    p.add_argument("--bound-iterations", type=int, default=100, help="L-BFGS iterations per start")
    p.add_argument("--mpc-selection", type=int, default=32)
    p.add_argument("--mpc-test", type=int, default=64)
    p.add_argument("--mpc-horizon", type=int, default=10, help="steps of the MPC's plan")
    p.add_argument("--mpc-iterations", type=int, default=5, help="L-BFGS iterations per control step")
    p.add_argument(
        "--informed-mpc",
        action="store_true",
        help="a variant with a scaled plant (a payload): also MPC on the plant's own model, which knows it",
    )
    p.add_argument(
        "--reuse",
        action="store_true",
        help="keep what DIR/baselines.json has (peers, MPC, bound) and run only what is missing (e.g. --runs)",
    )
    p.add_argument(
        "--robustness",
        type=int,
        default=0,
        help="score the peers (nominal model) and --runs under ROBUSTNESS on the first N test starts (0: not)",
    )
    p.add_argument("--out", type=Path, default=Path("outputs/model_based_baselines"))
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    command = "python scripts/model_based_baselines.py " + " ".join(shlex.quote(x) for x in (argv or sys.argv[1:]))
    cfg = compose(["+experiment=model_based", *a.overrides])
    nominal = Nominal(cfg)
    preset = a.preset or (DEFAULT_PRESET if not a.overrides else a.out / "tuned.py")
    a.out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    if a.tune:
        gains = tune(cfg, nominal, tuning_set("selection").take(a.tuning_starts))
        write_preset(preset, gains, command)
    else:
        gains = load_preset(preset)
    sets = {k: tuple(start_set_spec(k))[1:] for k in ("selection", "test")}
    result: dict = {"overrides": a.overrides, "sets": sets, "gains": gains, "command": command, "methods": {}}
    result["plant_is_nominal"] = nominal.plant_is_nominal  # else MPC's model is the nominal one, not the plant
    policies = peer_policies(cfg, nominal, gains)
    nb = {"selection": a.bound_selection, "test": a.bound_test}
    old = json.loads((a.out / "baselines.json").read_text()) if a.reuse else {"methods": {}, "bound": {}}
    if old["bound"].get("selection") or old["bound"].get("test"):  # a bound was run: its starts
        nb = {"selection": old["bound"]["n_selection"], "test": old["bound"]["n_test"]}
    result["methods"] = {k: v for k, v in old["methods"].items() if not k.startswith("learner")}
    result["bound"] = old["bound"]
    score_peers(result, policies, gains, cfg, nb)
    if not any(k in result["methods"].get(MPC, {}) for k in ("selection", "test")):
        score_mpc(result, nominal, gains, cfg, nb, a)
    if a.informed_mpc and not nominal.plant_is_nominal and MPC_INFORMED not in result["methods"]:
        score_mpc(result, Nominal(known_plant(cfg)), gains, cfg, nb, a, key=MPC_INFORMED)
    if not any(k in result["bound"] for k in ("selection", "test")):
        run_bound(result, policies, nominal, cfg, nb, a.bound_iterations)
    groups = load_groups(a.runs)
    if groups:
        score_runs(result, groups, cfg, nb)
    if a.robustness > 0:
        result["robustness"] = robustness(policies, groups, cfg, a.robustness, old.get("robustness"))
    elif "robustness" in old:  # --reuse: keep the earlier table (its learners: the runs it was given)
        result["robustness"] = old["robustness"]
    for name, row in result["methods"].items():
        for s in ("selection", "test"):
            m = row.get(f"{s}_bound_starts")
            if m and s in result["bound"]:
                row[f"gap_{s}"] = gap(m["eval_reward"], result["bound"][s]["eval_reward"])
    result["ties"] = ties(result)
    result["wall_s"] = time.time() - t0
    atomic.write_text(a.out / "baselines.json", json.dumps(result, indent=2, default=str))
    text = markdown(result)
    if "robustness" in result:
        n = next(iter(next(iter(result["robustness"].values())).values()))["n"]
        text += (
            f"\nRobustness: the first {n} test starts, every controller on the nominal model (the learner trained "
            "on the nominal arm unless its name says otherwise); mean episode reward (final abs(q)).\n\n"
            + robustness_table(result["robustness"])
        )
    atomic.write_text(a.out / "baselines.md", text)
    print(text)
    return result


def score_peers(result: dict, policies: dict, gains: dict, cfg, nb: dict) -> None:
    """Every cheap peer on both whole sets and on the bound's starts."""
    hows = {
        "pd_gravity (default gains)": "hand-tuned (kp 8, kd 1.5)",
        "pd_gravity": gains["pd_gravity"]["how"],
        "pid_gravity": gains["pid_gravity"]["how"],
        "computed_torque": gains["computed_torque"]["how"],
        "lqr": gains["lqr"]["how"],
    }
    for name, pol in tqdm(policies.items(), desc="scoring the peers"):
        row = result["methods"].setdefault(name, {"how": hows[name]})  # --reuse: what is missing only
        for s in ("selection", "test"):
            if s not in row:
                row[s] = score(pol, cfg, s)
            if nb[s] > 0 and f"{s}_bound_starts" not in row:
                row[f"{s}_bound_starts"] = score(pol, cfg, s, nb[s])


def known_plant(cfg):
    """``cfg`` with the simulated arm's masses and lengths written into its model (the scales folded
    in, ranges (1, 1)): the same plant, now known to a controller built from it (an informed peer)."""
    c = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))
    p = plant_params(arm_config(cfg.env))
    c.env.link_mass, c.env.link_length = list(p.masses), list(p.lengths)
    c.env.mass_scale_range, c.env.length_scale_range = [1.0, 1.0], [1.0, 1.0]
    return c


def score_mpc(result: dict, nominal: Nominal, gains: dict, cfg, nb: dict, a, key: str = MPC) -> None:
    """MPC on the first starts of each set (its cost: an optimisation per control step and start),
    on ``nominal``'s model (the controllers' nominal one, or :func:`known_plant`'s for ``key``
    :data:`MPC_INFORMED`)."""
    rho = gains["lqr"]["rho"]
    mpc = {
        "how": f"not tuned: horizon {a.mpc_horizon} steps, <= {a.mpc_iterations} L-BFGS iterations per step, "
        f"LQR cost-to-go as terminal cost (rho {rho:g})"
    }
    for s, n in (("selection", a.mpc_selection), ("test", a.mpc_test)):
        if n > 0:
            make = lambda: nominal.mpc(rho, a.mpc_horizon, a.mpc_iterations)  # noqa: E731
            mpc[s] = score(make(), cfg, s, n)
            if n == nb[s]:
                mpc[f"{s}_bound_starts"] = mpc[s]
            elif n > nb[s] > 0:
                mpc[f"{s}_bound_starts"] = score(make(), cfg, s, nb[s])
    result["methods"][key] = mpc


def run_bound(result: dict, policies: dict, nominal: Nominal, cfg, nb: dict, iterations: int) -> None:
    """The bound: per start, L-BFGS on the plant's exact step (``nominal.plant_rollout``) from the
    LQR's torques (the best cheap peer), replayed through the env."""
    bound: dict = {"n_selection": nb["selection"], "n_test": nb["test"], "iterations": iterations}
    if nominal.plant_rollout is None and max(nb.values()) > 0:  # the refusal, naming the field
        plant_params(arm_config(cfg.env))
    for s in ("selection", "test"):
        n = nb[s]
        if n < 1:
            continue
        q0, qd0 = (x.to(torch.float64) for x in start_set(s, cfg.env, n))
        init = rollout_torques(policies["lqr"], cfg, s, n)
        taus = np.empty_like(init)
        for b in tqdm(range(n), desc=f"bound, {s} starts", unit="start"):
            x0 = np.concatenate([q0[b].numpy(), qd0[b].numpy()])
            taus[b], _, _ = optimise_torques(
                nominal.plant_rollout,
                x0,
                init[b],
                nominal.tau_max.double().numpy(),
                nominal.w_q,
                nominal.w_qd,
                nominal.q_target.double().numpy(),
                iterations,
            )
        bound[s] = score(nominal.open_loop(taus), cfg, s, n)
    result["bound"] = bound
    result["methods"]["bound (open-loop optimum, per start)"] = {
        "how": f"L-BFGS over the 200 x 4 torques per start ({iterations} iterations) from the LQR's",
        **{f"{s}_bound_starts": bound[s] for s in ("selection", "test") if s in bound},
    }


#: The encoder noise of the robustness table: the std (rad) of the Gaussian error of every measured angle.
ENCODER_NOISE = 1e-3
#: The conditions of the robustness table, ``(name, plant, encoder noise std in rad)``; every
#: controller keeps the nominal model.
ROBUSTNESS = (
    ("nominal", PlantCondition("nominal"), 0.0),
    ("masses +20 %", PlantCondition("masses +20 %", mass_scale=1.2), 0.0),
    ("masses -20 %", PlantCondition("masses -20 %", mass_scale=0.8), 0.0),
    ("lengths +10 %", PlantCondition("lengths +10 %", length_scale=1.1), 0.0),
    ("lengths -10 %", PlantCondition("lengths -10 %", length_scale=0.9), 0.0),
    ("constant disturbance 1 N m", PlantCondition("dist", disturbance="constant", disturbance_scale=1.0), 0.0),
    (f"encoder noise {ENCODER_NOISE:g} rad", PlantCondition("nominal"), ENCODER_NOISE),
)


class NoisyEncoders(TensorDictModuleBase):
    """``policy`` fed measured angles: ``q`` (and the angle part of ``observation``, in its
    ``obs_q_scale`` units) plus N(0, ``std``^2) per step, drawn from a generator seeded with ``seed``;
    the env's true state is untouched."""

    def __init__(self, policy, std: float, obs_q_scale: float = 1.0, seed: int = 0) -> None:
        super().__init__()
        self.policy, self.std, self.obs_q_scale = policy, float(std), float(obs_q_scale)
        self.in_keys, self.out_keys = list(policy.in_keys), list(policy.out_keys)
        self.gen = torch.Generator().manual_seed(seed)

    def forward(self, td):
        q = td.get("q")
        noise = self.std * torch.randn(q.shape, generator=self.gen, dtype=q.dtype)
        seen = td.clone(False)
        seen.set("q", q + noise)
        if "observation" in td.keys():
            obs = td.get("observation").clone()
            obs[..., : q.shape[-1]] += noise / self.obs_q_scale
            seen.set("observation", obs)
        out = self.policy(seen)
        for k in self.out_keys:
            td.set(k, out.get(k))
        return td


def robustness(policies: dict, groups: dict, cfg, n: int, done: Optional[dict] = None) -> dict:
    """``{condition: {method: metrics}}`` on the first ``n`` test starts; learners (one per
    experiment, on the task's plant under the condition): mean and std over runs. Cells in ``done``
    (an earlier table, ``--reuse``) are kept, not run again."""
    keep = (lambda m: not m.startswith("learner")) if groups else (lambda m: True)  # runs given: score them anew
    out: dict = {k: {m: v for m, v in row.items() if keep(m)} for k, row in (done or {}).items()}
    noisy = lambda pol, c, std: NoisyEncoders(pol, std, c.env.obs_q_scale) if std > 0 else pol  # noqa: E731
    for name_c, cond, std in tqdm(ROBUSTNESS, desc="robustness, test starts"):
        row = out.setdefault(name_c, {})
        for name, pol in policies.items():
            if name not in row:
                row[name] = score(noisy(pol, cfg, std), cond.apply(cfg), "test", n)
        for name, members in groups.items():
            if name in row:
                continue
            ms = [
                score(noisy(run.actor, run.cfg, std), cond.apply(on_task(run.cfg, cfg)), "test", n)
                for _, run in members
            ]
            agg = aggregate(ms)
            agg["n_seeds"] = len(ms)
            row[name] = agg
    return out


def robustness_table(rob: dict) -> str:
    methods = list(next(iter(rob.values())))
    lines = ["| condition | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
    for cond, row in rob.items():
        cells = []
        for m in methods:
            v = row[m]
            sd = f" ± {v['eval_reward_seed_std']:.2f}, {v['n_seeds']} seeds" if "eval_reward_seed_std" in v else ""
            cells.append(f"{v['eval_reward']:.2f}{sd} ({v['final_q']:.3f} rad)")
        lines.append(f"| {cond} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


#: The env options a trained run keeps when it is scored on the task: how it reads its state.
OBS_OPTIONS = ("extra_obs", "obs_q_scale", "obs_qd_scale")


def on_task(run_cfg, cfg):
    """``run_cfg`` with the task's plant: ``cfg.env`` (the evaluated task, a variant's overrides
    included) but the run's own observation options. A run trained with domain randomisation is
    scored on the task's arm, not on the randomised ones it was trained on."""
    c = OmegaConf.create(OmegaConf.to_container(run_cfg, resolve=True))
    env = OmegaConf.create(OmegaConf.to_container(cfg.env, resolve=True))
    for key in OBS_OPTIONS:
        env[key] = run_cfg.env[key]
    c.env = env
    return c


def learner_name(run_cfg) -> str:
    return f"learner ({run_cfg.run_name})"


def load_groups(runs) -> dict:
    """The runs grouped by their ``run_name`` (the experiment), in the order given: one learner row each."""
    groups: dict = {}
    for r in runs:
        run = load_run(r, "last")
        groups.setdefault(learner_name(run.cfg), []).append((Path(r).name, run))
    return groups


def aggregate(ms: list) -> dict:
    agg = {k: float(np.mean([m[k] for m in ms])) for k in ms[0]}
    agg["eval_reward_seed_std"] = float(np.std([m["eval_reward"] for m in ms]))
    agg["seeds"] = [m["eval_reward"] for m in ms]
    return agg


def score_runs(result: dict, groups: dict, cfg, nb: dict) -> None:
    """Trained runs' last actors on both sets and the bound's starts, on the task's plant
    (:func:`on_task`): one row per experiment, mean and std over its runs."""
    for name, members in groups.items():
        per: dict = {s: [] for s in ("selection", "test", "selection_bound_starts", "test_bound_starts")}
        for _, run in tqdm(members, desc=f"scoring {name}"):
            c = on_task(run.cfg, cfg)
            for s in ("selection", "test"):
                per[s].append(score(run.actor, c, s))
                if nb[s] > 0:
                    per[f"{s}_bound_starts"].append(score(run.actor, c, s, nb[s]))
        row: dict = {
            "how": f"{run.cfg.agent.name.upper()} as trained, {len(members)} seeds: {', '.join(d for d, _ in members)}"
        }
        row.update({s: aggregate(ms) for s, ms in per.items() if ms})
        result["methods"][name] = row


if __name__ == "__main__":
    main()
