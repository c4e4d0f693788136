"""Cost of a model-based training run: the previous settings against the current ones, same process.

    python scripts/diagnostics/model_based_speed.py [--episodes 48] [--rounds 2] [--set learners|levers]

Trains ``+experiment=model_based`` for ``--episodes`` episodes (no evaluations, figures or
checkpoints) with each variant of the chosen set (:data:`SETS`: ``learners``, the two-critic
learner of 17 Dec against today's four critics, one and two torch threads; ``levers``, 15 Dec's
cost levers on today's learner), alternating them ``--rounds`` times, and prints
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
#: (name, overrides of +experiment=model_based): the settings before the TD3 learner, then the parts of
#: the fast setting one by one (written out, so the table does not depend on the YAML's defaults).
LEVERS = (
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
#: The model-based learners: the first (the reference of the ratios) is 17 Dec's two critics with
#: the actor on the first, the others today's experiment (four critics, the actor on their mean).
LEARNERS = (
    ("two critics, actor on the first (17 Dec)", ["agent.num_qvalue_nets=2", "agent.actor_q=first"]),
    ("four critics, actor on their mean (model_based)", []),
    ("four critics, actor on their mean, 2 torch threads", ["num_threads=2"]),
)
SETS = {"learners": LEARNERS, "levers": LEVERS}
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
    p.add_argument("--set", choices=sorted(SETS), default="learners")
    a = p.parse_args()
    variants = SETS[a.set]
    torch.set_num_threads(1)
    cpu = {name: [] for name, _ in variants}
    wall = {name: [] for name, _ in variants}
    for _ in range(a.rounds):
        for name, overrides in variants:
            cfg = compose(["+experiment=model_based", f"train.episodes={a.episodes}", *QUIET, *overrides])
            with tempfile.TemporaryDirectory() as d:
                c0, w0 = time.process_time(), time.perf_counter()
                train(cfg, d)
                cpu[name].append(time.process_time() - c0)
                wall[name].append(time.perf_counter() - w0)
    ref_cpu, ref_wall = min(cpu[variants[0][0]]), min(wall[variants[0][0]])
    print(f"{a.episodes} episodes, best of {a.rounds} rounds (CPU s; wall s beside)\n")
    print("| variant | CPU s | wall s | CPU / first's | wall / first's | projected wall s at 1800 episodes |")
    print("|---|---|---|---|---|---|")
    for name, _ in variants:
        c, w = min(cpu[name]), min(wall[name])
        row = f"| {name} | {c:.1f} | {w:.1f} | {c / ref_cpu:.2f}x | {w / ref_wall:.2f}x |"
        print(f"{row} {w * PAPER_EPISODES / a.episodes:.0f} |")


if __name__ == "__main__":
    main()
