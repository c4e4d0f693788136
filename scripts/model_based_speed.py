"""Cost of a model-based training run: the previous settings against the current ones, same process.

    python scripts/model_based_speed.py [--episodes 48] [--rounds 2]

Trains ``+experiment=model_based`` for ``--episodes`` episodes (no evaluations, figures or
checkpoints) with each variant of :data:`VARIANTS`, alternating them ``--rounds`` times, and prints
each one's CPU time (``time.process_time``, less sensitive than wall time to other jobs on a
shared machine) and wall time per episode, the ratio to the first variant, and the projection to
the paper's 1800 episodes.
"""

from __future__ import annotations

import argparse
import tempfile
import time

import torch

from snake_rl.config import compose
from snake_rl.training import train

PAPER_EPISODES = 1800
#: (name, overrides of +experiment=model_based): the settings before issue 10, then the parts of
#: the fast setting one by one (written out, so the table does not depend on the YAML's defaults).
VARIANTS = (
    (
        "before: batch 64, 1600 updates/iter, default dynamics",
        ["agent.batch_size=64", "train.updates_per_batch=1600", "env.dynamics_algorithm=auto"],
    ),
    (
        "closed-form dynamics only",
        ["agent.batch_size=64", "train.updates_per_batch=1600", "env.dynamics_algorithm=closed_form"],
    ),
    (
        "batch 128, 400 updates/iter, closed-form dynamics",
        ["agent.batch_size=128", "train.updates_per_batch=400", "env.dynamics_algorithm=closed_form"],
    ),
)
QUIET = [
    "train.eval_at=[]",
    "train.eval_final=false",
    "train.checkpoint_every=0",
    "train.keep_best=false",
    "train.plots=false",
    "train.progress=false",
]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=48)
    p.add_argument("--rounds", type=int, default=2)
    a = p.parse_args()
    torch.set_num_threads(1)
    cpu = {name: [] for name, _ in VARIANTS}
    wall = {name: [] for name, _ in VARIANTS}
    for _ in range(a.rounds):
        for name, overrides in VARIANTS:
            cfg = compose(["+experiment=model_based", f"train.episodes={a.episodes}", *QUIET, *overrides])
            with tempfile.TemporaryDirectory() as d:
                c0, w0 = time.process_time(), time.perf_counter()
                train(cfg, d)
                cpu[name].append(time.process_time() - c0)
                wall[name].append(time.perf_counter() - w0)
    ref = min(cpu[VARIANTS[0][0]])
    print(f"{a.episodes} episodes, best of {a.rounds} rounds (CPU s; wall s beside)\n")
    print("| variant | CPU s | wall s | CPU ratio to before | projected CPU s at 1800 episodes |")
    print("|---|---|---|---|---|")
    for name, _ in VARIANTS:
        c, w = min(cpu[name]), min(wall[name])
        print(f"| {name} | {c:.1f} | {w:.1f} | {ref / c:.2f}x | {c * PAPER_EPISODES / a.episodes:.0f} |")


if __name__ == "__main__":
    main()
