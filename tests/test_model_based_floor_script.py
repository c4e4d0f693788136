"""scripts/diagnostics/model_based_floor.py: the matrix-product recorder, its FLOP count against torch's own
counter and against 2 m n k written out, the replay of recorded strides, the alternating rounds, the run projection, and
the whole script on the tiny arm."""

import time

import pytest
import torch

from tests.scripts import load_script
from tests.tiny import TINY_ARM

floor = load_script("diagnostics/model_based_floor")


def _products():
    a, b = torch.randn(5, 3), torch.randn(3, 7)
    x, w = torch.randn(2, 4, 6), torch.randn(2, 9, 6)
    bias = torch.randn(2, 1, 9)
    (a @ b).relu()  # mm, then an op that is not recorded
    torch.baddbmm(bias, x, w.transpose(1, 2))
    torch.addmm(torch.randn(7), a, b)


def test_records_each_matmul_in_order_with_shapes_and_strides():
    got = floor.record_matmuls(_products)
    assert [p.op for p in got] == ["mm", "baddbmm", "addmm"]
    bmm = got[1]
    assert [s for s, _ in bmm.operands] == [(2, 1, 9), (2, 4, 6), (2, 6, 9)]
    assert bmm.operands[2][1] == (54, 1, 6)  # the transposed view's strides, kept
    assert [p.flops for p in got] == [2 * 5 * 3 * 7, 2 * 2 * 4 * 6 * 9, 2 * 5 * 3 * 7]


def test_flops_agree_with_torch_counter():
    assert floor.count_flops(_products) == sum(p.flops for p in floor.record_matmuls(_products))


def test_replay_builds_operands_with_the_recorded_layout():
    bmm = floor.record_matmuls(_products)[1]
    ops = bmm.tensors()
    assert [(tuple(t.shape), t.stride()) for t in ops] == [(s, st) for s, st in bmm.operands]
    assert bmm.run(ops).shape == (2, 4, 9)


def test_paired_rounds_are_abba_rounds_of_the_training_benchmark():
    calls = []
    ta, tb = floor.paired_rounds(lambda: calls.append("a"), lambda: calls.append("b"), 3)
    assert calls == ["a", "b", "b", "a"] * 3
    assert len(ta) == len(tb) == 3 and min(ta + tb) >= 0
    slow = lambda: time.sleep(0.01)  # noqa: E731
    a_s, b_s = floor.abba_seconds(slow, lambda: None)
    assert a_s >= 0.02 > b_s  # each side's two calls summed


def test_projection_adds_iterations_and_evaluations():
    assert floor.projection(10, 0.5, 2.0, 3, 1.5) == pytest.approx(10 * 2.5 + 4.5)


def test_script_on_the_tiny_arm(capsys):
    floor.main(["--iterations", "1", "--rounds", "2", "--per-product", *TINY_ARM, "train.episodes=4"])
    out = capsys.readouterr().out
    assert "2 iterations of 2 episodes, 3 updates each" in out
    for row in ("| collection, one iteration |", "| **projected run** |", "| products' share", "| floor of the run's"):
        assert row in out
    mflop = float(out.split("| floating-point work (FlopCounterMode) | ")[1].split(" MFLOP")[0])
    assert mflop > 0
    per_update = float(out.split("| matrix products | ")[1].split(" per update")[0])
    table = out.split("| product (operand shapes) | per update | time of one | rate |")[1]
    counts = [float(r.split(" | ")[1]) for r in table.strip().splitlines()[1:] if r.startswith("| ")]
    assert sum(counts) == pytest.approx(per_update)
