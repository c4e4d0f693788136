"""Latency of an exported policy: microseconds per action, batch 1, one core.

    python scripts/bench_deploy.py [--run RUN_DIR] [--checkpoint last|best] [--rounds 15] [--calls 2000] [--cpu 0]

Exports the run's actor (default: a fresh one-episode run of ``+experiment=model_based``, the
paper's actor FC128-FC200, in a temporary folder) as TorchScript and ONNX and times, in the same
process and interleaved round by round, one observation -> one action through:

* ``torchrl actor``: the checkpoint's TorchRL actor on a TensorDict (the peer: what training uses);
* ``torch eager``: the same network and tanh map as a plain ``nn.Module`` on a tensor;
* ``deploy torchscript`` / ``deploy onnx``: :class:`snake_rl.deploy.Policy` on a NumPy array
  (conversion in and out included).

One intra-op thread everywhere, the process pinned to ``--cpu``. Prints a Markdown table (median
over rounds of the mean per call, and the best round) and the load average before and after.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

RUN = [
    "+experiment=model_based",
    "train.episodes=1",
    "train.num_envs=1",
    "env.max_steps=8",
    "train.eval_at=[]",
    "train.warmup_frames=100000",
    "train.progress=false",
    "train.plots=false",
    "train.keep_best=false",
]


def _timed(fn, calls: int) -> float:
    t0 = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - t0) / calls * 1e6


def latency_rows(fns: dict, peer: str, calls: int, rounds: int, unit: str, over: str) -> list[str]:
    """Warm every callable of ``fns`` up, time them alternated over ``rounds`` rounds of ``calls``
    calls, and return the markdown table rows: the median and best round per call in microseconds
    (``unit``: "action", "sample") and the speed-up over ``fns[peer]`` (``over`` names it)."""
    for fn in fns.values():  # warm-up (TorchScript profiles its first calls)
        _timed(fn, max(calls // 10, 10))
    times = {k: [] for k in fns}
    for _ in range(rounds):
        for k, fn in fns.items():
            times[k].append(_timed(fn, calls))
    ref = statistics.median(times[peer])
    rows = [f"| runtime | us/{unit} (median of rounds) | best round | speed-up over {over} |", "|---|---:|---:|---:|"]
    for k, ts in times.items():
        med = statistics.median(ts)
        rows.append(f"| {k} | {med:.1f} | {min(ts):.1f} | {ref / med:.2f}x |")
    return rows


def add_timing_args(p: argparse.ArgumentParser) -> None:
    """The options of a latency benchmark: ``--rounds``, ``--calls`` and the ``--cpu`` to pin to."""
    p.add_argument("--rounds", type=int, default=15)
    p.add_argument("--calls", type=int, default=2000, help="calls per runtime per round")
    p.add_argument("--cpu", type=int, default=0, help="the core to pin the process to (-1: no pinning)")


def prepare_timing(args) -> tuple:
    """Check ``--rounds`` and ``--calls``, pin the process to ``--cpu``, one torch thread; returns
    the load average before the benchmark (its table reports it)."""
    if args.rounds < 1 or args.calls < 1:
        raise SystemExit(f"--rounds and --calls must be >= 1, got {args.rounds}, {args.calls}")
    if hasattr(os, "sched_setaffinity") and args.cpu >= 0:
        os.sched_setaffinity(0, {args.cpu})
    torch.set_num_threads(1)
    return os.getloadavg()


def main(argv=None) -> str:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", type=Path, default=None, help="a training run (default: a fresh tiny model-based run)")
    p.add_argument("--checkpoint", default="last", choices=["last", "best"])
    add_timing_args(p)
    args = p.parse_args(argv)
    load_before = prepare_timing(args)
    with tempfile.TemporaryDirectory(prefix="bench_deploy_") as tmp:
        return _bench(args, Path(tmp), load_before)


def _bench(args, tmp: Path, load_before) -> str:
    from tensordict import TensorDict

    from snake_rl import export
    from snake_rl.cli.runs import load_actor
    from snake_rl.deploy import Policy

    run = args.run
    if run is None:
        from snake_rl.config import compose
        from snake_rl.training import train

        run = tmp / "run"
        train(compose(RUN), str(run))
    actor = load_actor(run, args.checkpoint)[0]
    eager = export.deployable(actor)
    policies = {"torchscript": Policy(export.export(run, "torchscript", args.checkpoint, tmp / "ts"), threads=1)}
    try:
        policies["onnx"] = Policy(export.export(run, "onnx", args.checkpoint, tmp / "onnx"), threads=1)
    except export.ExportError as exc:
        print(f"onnx skipped: {exc}", file=sys.stderr)
    n = policies["torchscript"].obs_dim
    obs = np.random.default_rng(0).normal(size=n).astype(np.float32)
    x = torch.from_numpy(obs)[None]
    td = TensorDict({"observation": x}, [1])

    def torchrl_actor():
        with torch.no_grad():
            return actor(td.clone(False)).get("action")

    def torch_eager():
        with torch.no_grad():
            return eager(x)

    fns = {
        "torchrl actor (TensorDict)": torchrl_actor,
        "torch eager (nn.Module, tensor)": torch_eager,
        **{f"deploy {k} (Policy, NumPy)": (lambda pol=pol: pol(obs)) for k, pol in policies.items()},
    }
    rows = latency_rows(fns, "torchrl actor (TensorDict)", args.calls, args.rounds, "action", "the torchrl actor")
    load_after = os.getloadavg()
    text = "\n".join(rows) + (
        f"\n\nobs_dim {n}, batch 1, 1 thread on cpu {args.cpu}, {args.rounds} rounds x "
        f"{args.calls} calls; load average (1 min) {load_before[0]:.2f} before, "
        f"{load_after[0]:.2f} after; torch {torch.__version__}"
    )
    print(text)
    return text


if __name__ == "__main__":
    main()
