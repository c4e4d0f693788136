"""How fast this machine's core is right now: Gymnasium CartPole-v1 random steps per second.

    python scripts/diagnostics/machine_speed.py [--steps 100000]

One process, one core, random actions from the env's action space, reset at every episode end.
The docs quote it beside timings taken on the shared machine, whose speed drifts within a day
(``docs/benchmarks.md``): compare timings only where this rate was about the same. It is not
``scripts/bench_env.py --gym``'s CartPole-v1 row (``bench_env.gym_fn``: pre-drawn actions, and
``np.any`` on the done flags so that it also steps vector envs), which reads lower on the same
machine: compare a rate only with rates of the same probe.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym


def cartpole_rate(steps: int, seed: int = 0) -> float:
    """CartPole-v1 steps per second over ``steps`` random steps."""
    env = gym.make("CartPole-v1")
    env.reset(seed=seed)
    env.action_space.seed(seed)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=100_000)
    a = p.parse_args(argv)
    if a.steps < 1:
        p.error("--steps must be >= 1")
    print(
        f"{time.strftime('%Y-%m-%d %H:%M:%S %Z')} CartPole-v1 random steps/s on one core: {cartpole_rate(a.steps):,.0f}"
    )


if __name__ == "__main__":
    main()
