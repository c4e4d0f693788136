"""Score the model-based LQR and computed torque beyond the edges of their searches in
``scripts/model_based_baselines.py`` (the LQR's weight below its grid, computed torque's gains
above it), with the searches' own objective: the first 128 selection starts.

    python scripts/diagnostics/peer_search_edges.py [--rho 1e-3 1e-4 1e-5] [--kp 98.1 150 250 400 700]
        [--kd 25 39 60 90] [HYDRA OVERRIDES of +experiment=model_based, e.g. a variant]

Prints one line per candidate: the mean episode reward (higher is better).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # scripts/: the baselines script's module

from model_based_baselines import Nominal, tuning_score  # noqa: E402

from snake_rl.config import compose  # noqa: E402
from snake_rl.tasks.snake_arm import computed_torque_policy  # noqa: E402


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("overrides", nargs="*")
    p.add_argument("--rho", type=float, nargs="*", default=[1e-3, 1e-4, 1e-5])
    p.add_argument("--kp", type=float, nargs="*", default=[98.1, 150, 250, 400, 700])
    p.add_argument("--kd", type=float, nargs="*", default=[25, 39, 60, 90])
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    cfg = compose(["+experiment=model_based", *a.overrides])
    nominal = Nominal(cfg)
    for rho in a.rho:
        print(f"lqr rho {rho:g}: {tuning_score(nominal.lqr(rho), cfg):.2f}", flush=True)
    for kp in a.kp:
        for kd in a.kd:
            print(
                f"computed torque kp {kp:g} kd {kd:g}: {tuning_score(computed_torque_policy(cfg, kp, kd), cfg):.2f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
