#!/usr/bin/env python
"""Throughput of the snake dynamics and env, against MuJoCo on the same model, in one run.

Rows: n_links x batch x dtype. Columns, in environment steps per second (batch x steps / s):

* ``step``: ``SnakeDynamics.step`` (RK4 unless ``--integrator``, eager);
* ``step+c`` (``--compile``): the same with ``SnakeDynamics(compile=True)`` (torch.compile; its
  one-off warm-up is printed separately and not counted);
* ``env.step`` / ``env.rollout``: through ``snake_rl.envs.SnakeEnv`` (``substeps=1``, same dt),
  ``env.rollout`` with the env's random policy; ``env.step+c`` (``--env-compile``) with
  ``compile_dynamics=True``;
* ``mujoco``: ``mujoco.rollout`` of the same chain (``snake_rl.dynamics.mjcf``: two hinges per
  body, point masses, native armature, RK4, same dt, float64, ``--threads`` threads);
* ``x``: our throughput over MuJoCo's, measured in the same run, each number the best of
  ``--repeats`` interleaved tries (the machine may be shared: ratios are what to compare).

``--gym``: instead, ``snake_rl/SnakeArm-v0`` steps/s through ``gym.make`` on one thread
(``backend="numpy"`` and the old ``backend="torch"``, geared and light joints) against Gymnasium's
MuJoCo envs (``--gym-peers``), pre-drawn random actions, reset when an episode ends, and the
batched ``gym.make_vec`` env; ``x numpy`` is each row's rate over the numpy geared row.
``--small-batch``: instead, ``SnakeEnv`` (batch ``--small-batch-size``, the defaults) ``env.step``,
``core.step`` and ``dynamics.step`` with the default dynamics against
``SnakeEnv(dynamics_algorithm="closed_form")``.

Examples::

    python scripts/bench_env.py --gym                    # the Gymnasium env against MuJoCo's
    python scripts/bench_env.py --small-batch            # batch 8: default vs closed_form dynamics
    python scripts/bench_env.py --quick                  # n=10, batch 64 and 4096, float32
    python scripts/bench_env.py --quick --compile        # plus the torch.compile column
    python scripts/bench_env.py                          # the full table
    python scripts/bench_env.py --markdown table.md      # also write the table as markdown
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from typing import Callable, Optional

import numpy as np
import torch

from snake_rl.dynamics import SnakeDynamics, SnakeParams

DTYPES = {"float32": torch.float32, "float64": torch.float64}


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n-links", type=int, nargs="+", default=[2, 10])
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 64, 1024, 4096])
    ap.add_argument("--dtype", choices=sorted(DTYPES), nargs="+", default=["float32", "float64"])
    ap.add_argument("--dt", type=float, default=0.005, help="time step in s (default 0.005)")
    ap.add_argument("--integrator", choices=["rk4", "semi_implicit_euler"], default="rk4")
    ap.add_argument(
        "--algorithm",
        default="auto",
        help="SnakeDynamics(algorithm=...) of the step and env columns (compiled: the Numba kernel)",
    )
    ap.add_argument("--threads", type=int, default=2, help="torch and MuJoCo threads (default 2)")
    ap.add_argument("--repeats", type=int, default=5, help="best of this many interleaved tries (default 5)")
    ap.add_argument("--env-steps", type=int, default=20000, help="batch x steps per timed try (default 20000)")
    ap.add_argument(
        "--compile",
        action="store_true",
        help="add the SnakeDynamics(compile=True) column (a cold inductor compile takes minutes)",
    )
    ap.add_argument("--no-compile", action="store_true", help="no compiled column (the default; overrides --compile)")
    ap.add_argument(
        "--compile-n-links",
        type=int,
        nargs="+",
        default=None,
        help="only these n_links get the compiled column (default: all); a cold compile takes minutes",
    )
    ap.add_argument(
        "--compile-dtype",
        choices=sorted(DTYPES),
        nargs="+",
        default=None,
        help="only these dtypes get the compiled column (default: all)",
    )
    ap.add_argument(
        "--env-compile", action="store_true", help="add an env.step column with SnakeEnv(compile_dynamics=True)"
    )
    ap.add_argument("--no-env", action="store_true", help="skip the SnakeEnv columns")
    ap.add_argument("--no-mujoco", action="store_true", help="skip MuJoCo")
    ap.add_argument("--quick", action="store_true", help="n_links 10, batch 64 and 4096, float32, 3 repeats")
    ap.add_argument("--markdown", type=str, default=None, help="also write the table to this markdown file")
    ap.add_argument("--gym", action="store_true", help="only the Gymnasium rows (one thread)")
    ap.add_argument("--gym-steps", type=int, default=20000, help="steps per timed try of the fast gym rows")
    ap.add_argument(
        "--gym-peers",
        nargs="*",
        default=["CartPole-v1", "InvertedDoublePendulum-v5", "Reacher-v5"],
        help="Gymnasium ids timed beside SnakeArm-v0 (the MuJoCo ones need gymnasium[mujoco])",
    )
    ap.add_argument("--small-batch", action="store_true", help="only the small-batch SnakeEnv rows (one thread)")
    ap.add_argument("--small-batch-size", type=int, default=8)
    args = ap.parse_args(argv)
    if args.quick:
        args.n_links, args.batch, args.dtype, args.repeats = [10], [64, 4096], ["float32"], 3
    for name in ("threads", "repeats", "env_steps"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1")
    if not args.dt > 0:
        ap.error("--dt must be > 0")
    if min(args.batch) < 1 or min(args.n_links) < 1:
        ap.error("--batch and --n-links must be >= 1")
    return args


def _state(n: int, batch: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-1.0, 1.0, (batch, 2 * n))
    tau = rng.uniform(-0.05, 0.05, (batch, 2 * n))
    return q, tau


def ours_fn(
    params, batch, dtype, dt, integrator, steps, compile_, algorithm="auto"
) -> tuple[Callable[[], None], float]:
    """A callable stepping ``steps`` times, and its warm-up time in s (the first call)."""
    extra = dict(compile=True) if compile_ else {}  # (so the script also runs against older versions)
    if algorithm != "auto":
        extra["algorithm"] = algorithm
    dyn = SnakeDynamics(params, dtype=dtype, integrator=integrator, **extra)
    q0, tau = (torch.as_tensor(x, dtype=dtype) for x in _state(params.n_links, batch))
    qd0 = torch.zeros_like(q0)

    def run():
        q, qd = q0, qd0
        for _ in range(steps):
            q, qd = dyn.step(q, qd, tau, dt)
        if not torch.isfinite(q).all():
            raise RuntimeError("our simulation diverged")

    t = time.perf_counter()
    run()
    return run, time.perf_counter() - t


def env_fns(n, batch, dtype, dt, integrator, steps, compile_=False, algorithm="auto"):
    from snake_rl.envs import SnakeEnv

    env = SnakeEnv(
        n_links=n,
        batch_size=[batch],
        dtype=dtype,
        dt=dt,
        substeps=1,
        integrator=integrator,
        seed=0,
        compile_dynamics=compile_,
        dynamics_algorithm=algorithm,
    )
    td0 = env.reset()
    action = env.full_action_spec["action"].rand() * 0.01

    def step():
        td = td0.clone()
        for _ in range(steps):
            td["action"] = action
            td = env.step(td)["next"]

    def rollout():
        with torch.no_grad():
            env.rollout(steps, tensordict=td0.clone(), auto_reset=False, break_when_any_done=False)

    step()
    rollout()
    return step, rollout


def mujoco_fn(params, batch, dt, steps, threads) -> Callable[[], None]:
    import mujoco
    from mujoco import rollout

    from snake_rl.dynamics.mjcf import mujoco_model

    model = mujoco_model(params, dt=dt, integrator="RK4")
    datas = [mujoco.MjData(model) for _ in range(threads)]
    nstate = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    q, tau = _state(params.n_links, batch)
    init = np.zeros((batch, nstate))
    init[:, 1 : 1 + model.nq] = q  # FULLPHYSICS = [time, qpos, qvel, act, ...]
    control = np.repeat(tau[:, None, :], steps, axis=1)
    state = np.zeros((batch, steps, nstate))
    sensordata = np.zeros((batch, steps, 0))

    def run():
        rollout.rollout(
            model, datas, init, control, nstep=steps, state=state, sensordata=sensordata, persistent_pool=True
        )

    run()
    if not np.isfinite(state).all():
        raise RuntimeError("MuJoCo diverged")
    return run


def best_of(fns: dict[str, Callable[[], None]], repeats: int) -> dict[str, float]:
    best = {k: float("inf") for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():  # interleaved, so load changes hit everyone alike
            t = time.perf_counter()
            fn()
            best[k] = min(best[k], time.perf_counter() - t)
    return best


def gym_fn(make: Callable, steps: int) -> Callable[[], None]:
    """``steps`` env steps with pre-drawn random actions, resetting when an episode ends."""
    env = make()
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(min(steps, 1000))]

    def run():
        for i in range(steps):
            _, _, term, trunc, _ = env.step(actions[i % len(actions)])
            if np.any(term) or np.any(trunc):
                env.reset()

    run()
    return run


def gym_main(args) -> int:
    import gymnasium as gym

    import snake_rl  # noqa: F401  (registers snake_rl/SnakeArm-v0)

    torch.set_num_threads(1)
    env_id, n, slow = "snake_rl/SnakeArm-v0", args.gym_steps, max(50, args.gym_steps // 100)
    rows = {  # name: (callable, env steps per call)
        "SnakeArm-v0 numpy, geared (default)": (gym_fn(lambda: gym.make(env_id), n), n),
        "SnakeArm-v0 numpy, geared, jit=False (Python kernels)": (gym_fn(lambda: gym.make(env_id, jit=False), n), n),
        "SnakeArm-v0 numpy, light": (gym_fn(lambda: gym.make(env_id, joints="light"), n), n),
        "SnakeArm-v0 numpy, paper kinematics": (gym_fn(lambda: gym.make(env_id, kinematics="paper"), n), n),
        "SnakeArm-v0 torch, geared": (gym_fn(lambda: gym.make(env_id, backend="torch"), slow), slow),
        "SnakeArm-v0 torch, light": (gym_fn(lambda: gym.make(env_id, backend="torch", joints="light"), slow), slow),
        "make_vec(num_envs=64), geared": (gym_fn(lambda: gym.make_vec(env_id, num_envs=64), slow), 64 * slow),
    }
    for peer in args.gym_peers:
        try:
            rows[peer] = (gym_fn(lambda p=peer: gym.make(p), n), n)
        except Exception as exc:  # gymnasium[mujoco] missing: say so, time the rest
            print(f"{peer} not available ({exc!r}); skipped", file=sys.stderr)
    best = best_of({k: fn for k, (fn, _) in rows.items()}, args.repeats)
    rate = {k: rows[k][1] / t for k, t in best.items()}
    base = rate["SnakeArm-v0 numpy, geared (default)"]
    jit = gym.make(env_id).unwrapped.task.jit
    print(
        f"gymnasium {gym.__version__}, 1 thread, best of {args.repeats}, env steps/s (gym.make wrappers included);"
        f" default numpy backend compiled with Numba: {jit}"
    )
    lines = ["| env | steps/s | x numpy |", "|---|---|---|"]
    lines += [f"| {k} | {fmt(r)} | {fmt(r / base)} |" for k, r in rate.items()]
    print("\n".join(lines))
    return 0


def small_batch_main(args) -> int:
    from snake_rl.dynamics import numba_arm
    from snake_rl.envs import SnakeEnv

    torch.set_num_threads(1)
    B, steps = args.small_batch_size, 50
    fns = {}
    variants = [("auto", "auto", False), ("closed_form", "closed_form", False)]
    if numba_arm.AVAILABLE:  # the closed form's rows compiled (default) and interpreted
        variants.append(("closed_form, Python kernels", "closed_form", True))
    for col, alg, python in variants:
        env = SnakeEnv(batch_size=[B], seed=0, dynamics_algorithm=alg)
        core, cfg = env.core, env.config
        td0 = env.reset()
        action = env.full_action_spec["action"].rand()

        def off(fn, python=python):
            def run():
                with numba_arm.disabled() if python else contextlib.nullcontext():
                    fn()

            return run

        def env_step(env=env, td0=td0, action=action):
            td = td0
            for _ in range(steps):
                td = env.step(td.set("action", action))["next"]

        def core_step(core=core, action=action):
            for _ in range(steps):
                core.step(action)

        def dyn_step(core=core, action=action):
            q, qd = core.q, core.qd
            for _ in range(steps):
                core.dynamics.step(q, qd, action, cfg.dt)

        for name, fn in (("env.step", env_step), ("core.step", core_step), ("dynamics.step", dyn_step)):
            off(fn)()
            fns[(name, col)] = off(fn)
    best = best_of(fns, args.repeats)
    cols = [c for c, _, _ in variants]
    print(
        f"SnakeEnv batch {B} (defaults: substeps {cfg.substeps}, {cfg.integrator}), 1 thread, best of {args.repeats};"
        f" ms per call; x = auto / closed_form; Numba: {numba_arm.AVAILABLE}"
    )
    lines = ["| call | " + " | ".join(cols) + " | x |", "|---" * (len(cols) + 2) + "|"]
    for name in ("env.step", "core.step", "dynamics.step"):
        ms = [best[(name, c)] / steps * 1e3 for c in cols]
        lines.append(f"| {name} | " + " | ".join(f"{m:.3g}" for m in ms) + f" | {ms[0] / ms[1]:.3g} |")
    print("\n".join(lines))
    return 0


def fmt(x: Optional[float]) -> str:
    return "-" if x is None else f"{x:.3g}"


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.gym:
        return gym_main(args)
    if args.small_batch:
        return small_batch_main(args)
    torch.set_num_threads(args.threads)
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        tqdm = None
    use_env = not args.no_env
    if use_env:
        try:
            import snake_rl.envs  # noqa: F401
        except ImportError as exc:
            print(f"SnakeEnv not importable ({exc}); skipping env columns", file=sys.stderr)
            use_env = False
    print(
        f"torch {torch.__version__}, {args.threads} threads, dt {args.dt}, integrator {args.integrator}, "
        f"best of {args.repeats}; env steps/s = batch x steps / wall time"
    )
    cols = ["n_links", "batch", "dtype", "step", "step+c", "env.step", "env.rollout"]
    cols += ["env.step+c"] if args.env_compile else []
    cols += ["mujoco", "x step", "x step+c"]
    rows, warmups = [], []
    configs = [(n, b, d) for n in args.n_links for d in args.dtype for b in args.batch]
    it = tqdm(configs, desc="bench", file=sys.stderr) if tqdm else configs
    for n, batch, dname in it:
        dtype = DTYPES[dname]
        params = SnakeParams(n_links=n, link_length=0.1, link_mass=0.1)
        steps = max(3, min(200, args.env_steps // batch))
        fns = {}
        fns["step"], _ = ours_fn(params, batch, dtype, args.dt, args.integrator, steps, False, args.algorithm)
        compiled = (
            args.compile
            and not args.no_compile
            and n in (args.compile_n_links or [n])
            and dname in (args.compile_dtype or [dname])
        )
        if compiled:
            fns["step+c"], warm = ours_fn(params, batch, dtype, args.dt, args.integrator, steps, True)
            warmups.append((n, batch, dname, warm))
        if use_env:
            fns["env.step"], fns["env.rollout"] = env_fns(
                n, batch, dtype, args.dt, args.integrator, steps, algorithm=args.algorithm
            )
            if args.env_compile and compiled:
                fns["env.step+c"], _ = env_fns(n, batch, dtype, args.dt, args.integrator, steps, compile_=True)
        if not args.no_mujoco and args.integrator == "rk4":
            fns["mujoco"] = mujoco_fn(params, batch, args.dt, steps, args.threads)
        best = best_of(fns, args.repeats)
        rate = {k: batch * steps / t for k, t in best.items()}
        mj = rate.get("mujoco")
        row = [str(n), str(batch), dname] + [fmt(rate.get(k)) for k in cols[3:-2]]
        row += [fmt(rate[k] / mj) if (mj and k in rate) else "-" for k in ("step", "step+c")]
        rows.append(row)
        if tqdm is None:
            print(" | ".join(row), flush=True)
    widths = [max(len(c), *(len(r[i]) for r in rows)) for i, c in enumerate(cols)]
    lines = ["| " + " | ".join(c.ljust(w) for c, w in zip(cols, widths)) + " |"]
    lines.append("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    lines += ["| " + " | ".join(v.rjust(w) for v, w in zip(r, widths)) + " |" for r in rows]
    table = "\n".join(lines)
    print(table)
    if warmups:
        print(
            "torch.compile warm-up (first step call, s): "
            + ", ".join(f"n={n} B={b} {d}: {w:.1f}" for n, b, d, w in warmups)
        )
    if args.markdown:
        with open(args.markdown, "w") as fh:
            fh.write(table + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
