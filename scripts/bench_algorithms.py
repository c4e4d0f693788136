"""ABA against Cholesky forward dynamics by batch size: where ``algorithm="auto"`` should switch.

For n_links in {2, 10} and a range of batch sizes, times ``SnakeDynamics.step`` (RK4, dt 5 ms,
float32) with ``algorithm="aba"`` and ``algorithm="cholesky"`` interleaved in the same run
(best of ``--repeats``), and prints the ratio cholesky_time / aba_time (> 1: ABA is faster).

    python scripts/bench_algorithms.py                 # 1 torch thread
    python scripts/bench_algorithms.py --threads 2
"""

from __future__ import annotations

import argparse
import time

import torch

from snake_rl.dynamics import SnakeDynamics, SnakeParams


def time_step(dyn: SnakeDynamics, batch: int, steps: int) -> float:
    gen = torch.Generator().manual_seed(0)
    q = 0.3 * torch.randn(batch, dyn.n_dof, generator=gen)
    qd = 0.3 * torch.randn(batch, dyn.n_dof, generator=gen)
    tau = torch.zeros(batch, dyn.n_dof)
    dyn.step(q, qd, tau, 0.005)  # warm-up
    start = time.perf_counter()
    for _ in range(steps):
        q, qd = dyn.step(q, qd, tau, 0.005)
    return (time.perf_counter() - start) / steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 16, 64, 256, 512, 1024, 4096])
    ap.add_argument("--links", type=int, nargs="+", default=[2, 10])
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    print(f"torch threads: {args.threads}; step = RK4, dt 5 ms, float32; times in ms per step")
    print(f"{'n_links':>7} {'batch':>6} {'aba':>9} {'cholesky':>9} {'chol/aba':>8}")
    for n in args.links:
        p = SnakeParams(n_links=n, link_length=1.0 / n, link_mass=1.0 / n)
        dyns = {a: SnakeDynamics(p, dtype=torch.float32, algorithm=a) for a in ("aba", "cholesky")}
        for b in args.batches:
            steps = max(2, min(50, 20000 // b))
            best = {a: float("inf") for a in dyns}
            for _ in range(args.repeats):
                for a, d in dyns.items():
                    best[a] = min(best[a], time_step(d, b, steps))
            ratio = best["cholesky"] / best["aba"]
            print(f"{n:>7} {b:>6} {best['aba'] * 1e3:>9.3f} {best['cholesky'] * 1e3:>9.3f} {ratio:>8.2f}")


if __name__ == "__main__":
    main()
