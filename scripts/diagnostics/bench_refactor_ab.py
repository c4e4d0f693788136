"""A/B timing of the env step (batch 8, the training physics) and the update path (300 DDPG updates from a
filled buffer): run it with PYTHONPATH set to each of two checkouts, alternating, and compare the lines.

    for tree in OLD NEW; do (cd $tree && PYTHONPATH=$tree python scripts/diagnostics/bench_refactor_ab.py); done
"""

import time

import torch
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from snake_rl.agents import Agent
from snake_rl.config import compose
from snake_rl.envs import SnakeEnv

torch.set_num_threads(1)
env = SnakeEnv(batch_size=[8], seed=0, armature=0.1, damping=0.5, substeps=4, wrap_angles=True)
td = env.reset()
a = env.full_action_spec["action"].rand()


def env_steps(n=200):
    t = env.reset()
    for _ in range(n):
        t = env.step(t.set("action", a))["next"]


cfg = compose(["preset=main_job"])
agent = Agent(cfg, 8, env.action_spec_unbatched)
data = env.rollout(200, break_when_any_done=False).reshape(-1)
rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10000), batch_size=64)
rb.extend(data)


def updates(n=300):
    agent.update_from(rb, n)


env_steps(20)
updates(20)
for name, fn, n in (("env_step", env_steps, 200), ("update", updates, 300)):
    times = []
    for _ in range(5):  # the best of 5 rounds
        t0 = time.perf_counter()
        fn(n)
        times.append(time.perf_counter() - t0)
    print(f"{name} {1e6 * min(times) / n:.1f} us")
