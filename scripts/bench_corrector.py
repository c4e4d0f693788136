"""Latency of the deployed residual corrector: microseconds per call, one sample, one core.

    python scripts/bench_corrector.py [--run RUN_DIR] [--checkpoint last|best] [--rounds 15] [--calls 2000] [--cpu 0]
                                      [--formats torchscript onnx]

The corrector of ``+experiment=closed_loop_online`` (default: an untrained actor of that
experiment's network, FC128-FC200 on the 18-value observation of look-ahead [1, 5, 10]; the cost
does not depend on the weights; ``--run``: a trained closed_loop_tracking run's last/best actor)
exported as TorchScript and ONNX, timed in the same process and interleaved round by round, one
sample (path ahead + measured tip -> set-point, the held offset updated) through:

* ``evaluation residual_setpoint (torchrl actor)``: the closed-loop evaluation's set-point method
  on the TorchRL actor (the peer: what ``python -m snake_rl.evaluation`` runs; its path ahead from
  the trajectory object, as there);
* ``deploy.Corrector torchscript`` / ``onnx``: :class:`snake_rl.deploy.Corrector` on NumPy arrays
  (observation building, the network, the offset and the set-point).

One intra-op thread everywhere, the process pinned to ``--cpu``. Prints a Markdown table (median
over rounds of the mean per call, and the best round) and the load average before and after.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_deploy import add_timing_args, latency_rows, prepare_timing  # noqa: E402  (the alternated latency table)


def _actor_and_cfg(run: Path | None, checkpoint: str):
    from omegaconf import OmegaConf
    from torchrl.data import Bounded

    from snake_rl.agents.networks import make_actor
    from snake_rl.config import compose
    from snake_rl.envs.closed_loop_tracking import observation_dim

    if run is not None:
        from snake_rl.cli.runs import load_actor

        actor, cfg, _ = load_actor(run, checkpoint)
        return actor, cfg, {"run_dir": str(run), "checkpoint": checkpoint}
    cfg = compose(["+experiment=closed_loop_online"])
    cfg = OmegaConf.create({"env": OmegaConf.to_container(cfg.env), "network": OmegaConf.to_container(cfg.network)})
    spec = Bounded(low=-torch.ones(3), high=torch.ones(3), shape=(3,))
    torch.manual_seed(0)
    layers = list(cfg.network.actor_layers) + list(cfg.network.actor_extra_hidden)
    actor = make_actor(observation_dim(len(cfg.env.lookahead)), spec, layers=layers).eval()
    return actor, cfg, {"untrained": "bench_corrector.py"}


def main(argv=None) -> str:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", type=Path, default=None, help="a closed_loop_tracking run (default: an untrained actor)")
    p.add_argument("--checkpoint", default="last", choices=["last", "best"])
    add_timing_args(p)
    p.add_argument("--formats", nargs="+", default=["torchscript", "onnx"], choices=["torchscript", "onnx"])
    args = p.parse_args(argv)
    load_before = prepare_timing(args)
    with tempfile.TemporaryDirectory(prefix="bench_corrector_") as tmp:
        return _bench(args, Path(tmp), load_before)


def _bench(args, tmp: Path, load_before) -> str:
    from snake_rl import export
    from snake_rl.deploy import Corrector
    from snake_rl.evaluation.tracking import residual_setpoint
    from snake_rl.trajectories import make_trajectory

    actor, cfg, source = _actor_and_cfg(args.run, args.checkpoint)
    c = cfg.env
    look = [int(h) for h in c.lookahead]
    correctors = {}
    for fmt in dict.fromkeys(args.formats):
        try:
            correctors[fmt] = Corrector(export.write_export(actor, cfg, None, fmt, tmp / fmt, source), 1)
        except export.ExportError as exc:
            print(f"{fmt} skipped: {exc}", file=sys.stderr)
    traj = make_trajectory("circle", center=[0.0, 0.65, 0.0], radius=0.3, plane="xz", period=100.0)
    method = residual_setpoint(
        actor,
        [traj],
        look,
        float(c.sample_dt),
        float(c.feature_scale),
        float(c.offset_bound),
        action=str(c.action),
        increment_bound=float(c.increment_bound),
    )
    t = 12.3
    times_ahead = torch.tensor([t] + [t + h * float(c.sample_dt) for h in look], dtype=torch.float64)
    path = traj.positions(times_ahead).numpy()
    x_des = torch.from_numpy(path[:1].copy())
    x_meas_np = path[0] + np.array([0.004, -0.003, 0.002])
    x_meas = torch.from_numpy(x_meas_np[None].copy())
    q = torch.zeros(1, 6, dtype=torch.float64)

    fns = {
        "evaluation residual_setpoint (torchrl actor)": lambda: method(t, x_meas, x_des, q, [0]),
        **{f"deploy.Corrector {k} (NumPy)": (lambda cor=cor: cor(path, x_meas_np)) for k, cor in correctors.items()},
    }
    peer = "evaluation residual_setpoint (torchrl actor)"
    rows = latency_rows(fns, peer, args.calls, args.rounds, "sample", "the evaluation's method")
    load_after = os.getloadavg()
    text = "\n".join(rows) + (
        f"\n\nobservation {9 + 3 * len(look)} values (look-ahead {look}), one sample per call, 1 thread on cpu "
        f"{args.cpu}, {args.rounds} rounds x {args.calls} calls; load average (1 min) {load_before[0]:.2f} before, "
        f"{load_after[0]:.2f} after; torch {torch.__version__}"
    )
    print(text)
    return text


if __name__ == "__main__":
    main()
