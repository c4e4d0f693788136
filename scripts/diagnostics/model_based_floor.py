"""Where a model-based training run's time goes, and the least its updates could cost on this machine.

    python scripts/diagnostics/model_based_floor.py [--threads 1] [--iterations 4] [OVERRIDE ...]

Builds ``+experiment=model_based`` (plus any Hydra ``OVERRIDE``, e.g. ``agent.num_qvalue_nets=2
agent.actor_q=first``) as :func:`snake_rl.training.train` does, fills its replay buffer with a
few collected iterations, and measures on ``--threads`` torch threads:

- the collection of one iteration (``train.num_envs`` envs x one episode, the TorchRL collector)
  and ``train.updates_per_batch`` updates on the filled buffer (medians of ``--iterations``);
- one evaluation (the task's evaluator, as the run calls it at every ``train.eval_at`` episode);
- the floating-point work of one update, counted by ``torch.utils.flop_counter.FlopCounterMode``
  over ``agent.policy_delay`` consecutive updates (one of them with the actor step), and the time
  of the same matrix products alone: every ``mm`` / ``addmm`` / ``bmm`` / ``baddbmm`` the updates
  call is recorded (shapes and strides, :func:`record_matmuls`) and replayed on fresh tensors,
  timed in rounds alternating with whole updates (a, b, b, a: :func:`paired_rounds`), so that the
  products' share of an update is a ratio of two times taken side by side;
- the machine's single-precision matrix-product rate at the update's largest product and at
  1024 x 1024 x 1024.

It prints the projection to the run's ``train.episodes`` (iterations x (collection + updates) +
evaluations x one evaluation) beside two floors of the updates: the run's update time x the
products' share, i.e. what the same updates would cost if everything but their matrix products
were free; and their floating-point work at the sgemm rate of the largest product, as if every
product, thin ones included, ran at that rate. ``--compile`` also times the update with its
gradient functions through ``torch.compile`` (a cold compile: a fresh inductor cache). Measure on
an idle machine (nothing else running): the numbers are times, and a shared machine's speed
drifts between runs (the shares drift less than the times).
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils.flop_counter import FlopCounterMode

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bench_train import abba_seconds  # noqa: E402  (scripts/bench_train.py: the paired a, b, b, a round)

MATMULS = ("mm", "addmm", "bmm", "baddbmm")
#: Updates (times policy_delay) per timed round of whole updates and of their replayed products.
REPEATS = 10
QUIET = [
    "train.checkpoint_every=0",
    "train.keep_best=false",
    "train.plots=false",
    "train.progress=false",
]


@dataclass(frozen=True)
class Product:
    """One recorded matrix product: the op's name and its operands' (shape, stride)."""

    op: str
    operands: tuple[tuple[tuple[int, ...], tuple[int, ...]], ...]

    @property
    def flops(self) -> int:
        """2 m n k (times the batch for bmm / baddbmm): the multiply-adds of the product."""
        a, b = self.operands[-2][0], self.operands[-1][0]
        batch = a[0] if len(a) == 3 else 1
        return 2 * batch * a[-2] * a[-1] * b[-1]

    def tensors(self) -> list[torch.Tensor]:
        """Fresh operands with the recorded shapes and strides (normal values)."""
        out = []
        for shape, stride in self.operands:
            span = 1 + sum((n - 1) * s for n, s in zip(shape, stride))
            out.append(torch.randn(max(span, 1)).as_strided(shape, stride))
        return out

    def run(self, tensors: list[torch.Tensor]) -> torch.Tensor:
        return getattr(torch, self.op)(*tensors)


class _Recorder(TorchDispatchMode):
    def __init__(self) -> None:
        super().__init__()
        self.products: list[Product] = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        name = func.overloadpacket.__name__
        if name in MATMULS:
            ops = tuple((tuple(t.shape), tuple(t.stride())) for t in args if isinstance(t, torch.Tensor))
            self.products.append(Product(name, ops))
        return func(*args, **(kwargs or {}))


def record_matmuls(fn) -> list[Product]:
    """The matrix products ``fn()`` calls, in order (other ops run but are not recorded)."""
    rec = _Recorder()
    with rec:
        fn()
    return rec.products


def count_flops(fn) -> int:
    """Floating-point operations of ``fn()`` by torch's own counter (matrix products: 2 m n k)."""
    counter = FlopCounterMode(display=False)
    with counter:
        fn()
    return int(counter.get_total_flops())


def sgemm_rate(m: int, k: int, n: int, repeats: int = 50) -> float:
    """Measured GFLOP/s of one float32 (m, k) @ (k, n) product on this process's threads."""
    a, b = torch.randn(m, k), torch.randn(k, n)
    for _ in range(3):
        a @ b
    return 2 * m * k * n / _median_time(lambda: a @ b, repeats) / 1e9


def projection(iterations: int, collect_s: float, updates_s: float, evaluations: int, eval_s: float) -> float:
    """Seconds of a run: its iterations' collection and updates plus its evaluations."""
    return iterations * (collect_s + updates_s) + evaluations * eval_s


def _median_time(fn, n: int) -> float:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def paired_rounds(a, b, rounds: int) -> tuple[list[float], list[float]]:
    """Seconds of ``a()`` and of ``b()`` per round, ``rounds`` rounds of :func:`abba_seconds`
    (a, b, b, a: each entry the sum of two calls)."""
    ta, tb = zip(*(abba_seconds(a, b) for _ in range(rounds)))
    return list(ta), list(tb)


def per_product(products: list[Product], operands: list[list[torch.Tensor]], repeats: int = 50) -> dict:
    """{(op, shapes): [count, seconds of one call (median of ``repeats``), flops of one call]} for
    each distinct product of ``products`` (same op and shapes), each replayed alone."""
    out: dict = {}
    for q, ops in zip(products, operands):
        key = (q.op, tuple(shape for shape, _ in q.operands))
        if key not in out:
            out[key] = [0, _median_time(lambda q=q, ops=ops: q.run(ops), repeats), q.flops]
        out[key][0] += 1
    return out


def _compiled_rounds(impl, updates, rounds: int) -> tuple[float, list[float], list[float]]:
    """(compile seconds, eager times, compiled times) of ``updates()`` with the fast update's
    hand-written critic and actor gradients as they are and through ``torch.compile`` (inductor),
    alternated; the instance's own methods are restored after."""
    names = ("manual_critic_grads", "manual_actor_grads")
    fast = [torch.compile(getattr(impl, n)) for n in names]

    def run(fns) -> None:
        for n, f in zip(names, fns):
            setattr(impl, n, f)
        try:
            updates()
        finally:
            for n in names:
                impl.__dict__.pop(n, None)

    before = os.environ.get("TORCHINDUCTOR_CACHE_DIR")
    with tempfile.TemporaryDirectory(prefix="inductor_") as cache:
        os.environ["TORCHINDUCTOR_CACHE_DIR"] = cache  # a cold compile, timed
        try:
            t0 = time.perf_counter()
            run(fast)  # the compilation
            compile_s = time.perf_counter() - t0
            eager, comp = paired_rounds(
                lambda: run([getattr(type(impl), n).__get__(impl) for n in names]), lambda: run(fast), rounds
            )
        finally:
            if before is None:
                os.environ.pop("TORCHINDUCTOR_CACHE_DIR")
            else:
                os.environ["TORCHINDUCTOR_CACHE_DIR"] = before
    return compile_s, eager, comp


def main(argv: list[str] | None = None) -> None:
    from snake_rl.config import compose

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads (the run's num_threads)")
    p.add_argument("--iterations", type=int, default=4, help="iterations timed for collection and updates")
    p.add_argument("--rounds", type=int, default=9, help="alternating rounds of whole updates and products")
    p.add_argument(
        "--compile", action="store_true", help="also time the update with torch.compile'd critic and actor gradients"
    )
    p.add_argument("--per-product", action="store_true", help="also print each distinct product's time and rate")
    p.add_argument("overrides", nargs="*", help="Hydra overrides of +experiment=model_based")
    a = p.parse_args(argv)
    if a.threads < 1 or a.iterations < 1 or a.rounds < 1:
        p.error("--threads, --iterations and --rounds must be >= 1")
    cfg = compose(["+experiment=model_based", *QUIET, f"num_threads={a.threads}", *a.overrides])
    threads_before = torch.get_num_threads()
    try:
        _measure(cfg, a)
    finally:
        torch.set_num_threads(threads_before)


def _measure(cfg, a: argparse.Namespace) -> None:
    from snake_rl.tasks import eval_seed
    from snake_rl.training.loop import Trainer

    t, ag_cfg = cfg.train, cfg.agent
    with tempfile.TemporaryDirectory() as run_dir:
        tr = Trainer(cfg, run_dir)
        tr.setup()
        it = iter(tr.collector)
        warm = max(1, math.ceil(t.warmup_frames / (t.num_envs * tr.T)))
        for _ in range(warm):  # the run's warm-up: the buffer holds whole iterations before any update
            tr.rb.extend(next(it).select(*tr.transition_keys).reshape(-1))
        collect, update = [], []
        for _ in range(a.iterations):
            t0 = time.perf_counter()
            batch = next(it)
            collect.append(time.perf_counter() - t0)
            tr.rb.extend(batch.select(*tr.transition_keys).reshape(-1))
            t0 = time.perf_counter()
            tr.agent.update_from(tr.rb, t.updates_per_batch)
            update.append(time.perf_counter() - t0)
            tr.collector.update_policy_weights_()
        evaluate = lambda: tr.task.evaluate(tr.agent.actor, cfg, tr.device, eval_seed(cfg))  # noqa: E731
        eval_s = _median_time(evaluate, 2)
        agent, delay = tr.agent, int(getattr(ag_cfg, "policy_delay", 1))
        n_batches = REPEATS * delay  # consecutive minibatches, as update_from cuts them
        with warnings.catch_warnings():  # the buffer's own batch_size differs on purpose here
            warnings.filterwarnings("ignore", message="Got conflicting batch_sizes")
            data = agent.impl.prepare(tr.rb.sample(n_batches * int(ag_cfg.batch_size)))
        parts = list(agent.impl.minibatches(data, int(ag_cfg.batch_size)))

        def updates() -> None:  # REPEATS x policy_delay updates: every policy_delay-th with the actor step
            for b in parts:
                agent.update_prepared(b)

        one_cycle = lambda: [agent.update_prepared(b) for b in parts[:delay]]  # noqa: E731
        flops = count_flops(one_cycle) / delay
        products = record_matmuls(one_cycle)
        operands = [q.tensors() for q in products]

        def replay() -> None:  # the same products, REPEATS times, each on its own fresh operands
            for _ in range(REPEATS):
                for q, ops in zip(products, operands):
                    q.run(ops)

        replay()
        t_upd, t_mm = paired_rounds(updates, replay, a.rounds)
        compiled = _compiled_rounds(agent.impl, updates, a.rounds) if a.compile else None
        by_product = per_product(products, operands) if a.per_product else None
        tr.collector.shutdown()
    n = 2 * REPEATS * delay  # updates per round and side: abba_seconds calls each side twice
    per_update_s, matmul_s = statistics.median(t_upd) / n, statistics.median(t_mm) / n
    share = sorted(m / u for u, m in zip(t_upd, t_mm))
    largest = max(products, key=lambda q: q.flops)
    la, lb = largest.operands[-2][0], largest.operands[-1][0]
    rate_update = sgemm_rate(la[-2] * (la[0] if len(la) == 3 else 1), la[-1], lb[-1])
    rate_1024 = sgemm_rate(1024, 1024, 1024, repeats=10)
    iters = math.ceil(t.episodes / t.num_envs)
    n_evals = len(t.eval_at) + int(bool(t.eval_final))
    coll, upd = statistics.median(collect), statistics.median(update)
    total = projection(iters, coll, upd, n_evals, eval_s)
    floor_updates = iters * upd * statistics.median(share)
    mm_flops = sum(q.flops for q in products) / delay
    print(f"+experiment=model_based {' '.join(a.overrides)}: {a.threads} thread(s), {t.episodes} episodes")
    print(f"= {iters} iterations of {t.num_envs} episodes, {t.updates_per_batch} updates each, {n_evals} evaluations\n")
    print("| part | measured | per run (s) |")
    print("|---|---|---|")
    print(f"| collection, one iteration | {coll:.3f} s | {iters * coll:.0f} |")
    ms_each = upd / t.updates_per_batch * 1e3
    print(f"| {t.updates_per_batch} updates | {upd:.3f} s ({ms_each:.2f} ms each) | {iters * upd:.0f} |")
    print(f"| one evaluation | {eval_s:.2f} s | {n_evals * eval_s:.0f} |")
    print(f"| **projected run** | | **{total:.0f} ({total / 60:.1f} min)** |\n")
    print(f"| one update ({a.rounds} rounds of a, b, b, a: {n} updates and their products each) | value |")
    print("|---|---|")
    print(f"| floating-point work (FlopCounterMode) | {flops / 1e6:.1f} MFLOP |")
    print(f"| matrix products | {len(products) / delay:.1f} per update, {mm_flops / 1e6:.1f} MFLOP |")
    print(f"| time, whole update (median) | {per_update_s * 1e3:.2f} ms |")
    print(f"| time, its matrix products replayed alone (median) | {matmul_s * 1e3:.2f} ms |")
    print(
        f"| products' share of the update, per round: median (min-max) | "
        f"{statistics.median(share):.0%} ({share[0]:.0%}-{share[-1]:.0%}) |"
    )
    print(f"| rate of the products replayed | {mm_flops / matmul_s / 1e9:.1f} GFLOP/s |")
    print(f"| sgemm at the largest product {largest.op} {la} x {lb} | {rate_update:.1f} GFLOP/s |")
    print(f"| sgemm 1024 x 1024 x 1024 | {rate_1024:.1f} GFLOP/s |")
    print(
        f"| floor of the run's updates (their products alone: share x {iters * upd:.0f} s) | "
        f"{floor_updates:.0f} s ({floor_updates / 60:.1f} min) |"
    )
    flop_floor = iters * t.updates_per_batch * mm_flops / (rate_update * 1e9)
    print(
        f"| floor of the run's updates at the largest product's sgemm rate for every product | "
        f"{flop_floor:.0f} s ({flop_floor / 60:.1f} min) |"
    )
    if compiled is not None:
        compile_s, eager, comp = compiled
        ratio = sorted(c / e for e, c in zip(eager, comp))
        print(
            f"| torch.compile'd gradients: compile {compile_s:.0f} s, update "
            f"{statistics.median(comp) / n * 1e3:.2f} ms against {statistics.median(eager) / n * 1e3:.2f} ms eager | "
            f"compiled / eager {statistics.median(ratio):.2f} ({ratio[0]:.2f}-{ratio[-1]:.2f}) |"
        )
    if by_product is not None:
        print("\n| product (operand shapes) | per update | time of one | rate |")
        print("|---|---|---|---|")
        for (op, shapes), (count, sec, fl) in sorted(by_product.items(), key=lambda kv: -kv[1][0] * kv[1][1]):
            dims = " x ".join(str(sh) for sh in shapes)
            print(f"| {op} {dims} | {count / delay:g} | {sec * 1e6:.0f} us | {fl / sec / 1e9:.1f} GFLOP/s |")


if __name__ == "__main__":
    main()
