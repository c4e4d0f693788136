"""Closed-loop comparison: its batched conditions against separate closed_loop runs."""

import pytest
import torch

from snake_rl.controllers import PID, closed_loop
from snake_rl.dynamics import SnakeDynamics, SnakeParams
from snake_rl.evaluation.mismatch import Condition, closed_loop_table, compare_closed_loop
from snake_rl.trajectories import Circle

DT, SAMPLE_DT, DURATION = 0.01, 0.1, 0.4


@pytest.fixture(scope="module")
def setup():
    torch.set_num_threads(1)
    dyn = SnakeDynamics(SnakeParams(n_links=2, link_length=0.3, link_mass=0.5))
    trs = [
        Circle(center=(0.0, 0.3, 0.0), radius=0.1, period=4.0),
        Circle(center=(0.1, 0.25, 0.0), radius=0.05, period=3.0, plane="xy"),
    ]
    return dyn, trs


def make_pid(model):
    return PID(model.n_dof, model=model, dt=DT)


def shift(o):
    """A fixed 'correction': the set-point is the measured tip moved 1 cm along x."""
    return o + torch.tensor([0.01, 0.0, 0.0], dtype=o.dtype)


def test_rows_match_separate_runs(setup):
    dyn, trs = setup
    conds = [Condition("nominal"), Condition("heavy", mass_scale=1.2)]
    rows = compare_closed_loop(shift, dyn, make_pid, trs, DURATION, DT, SAMPLE_DT, conditions=conds)
    assert [r["condition"] for r in rows] == ["nominal", "heavy"]
    for row, c in zip(rows, conds):
        plant = dyn.scaled(length_scale=c.length_scale, mass_scale=c.mass_scale)
        ref = closed_loop(plant, make_pid(dyn), trs, DURATION, control_dt=DT, sample_dt=SAMPLE_DT)
        err = (ref["x_tip"] - ref["x_des"]).norm(dim=-1)
        assert row["pid_mean_error"] == pytest.approx(float(err.mean()), rel=1e-9)
        fn = lambda t, x_meas, x_des: shift(x_meas.float()).double()  # noqa: E731
        cor = closed_loop(plant, make_pid(dyn), trs, DURATION, control_dt=DT, sample_dt=SAMPLE_DT, setpoint_fn=fn)
        err_c = (cor["x_tip"] - cor["x_des"]).norm(dim=-1)
        assert row["corrected_mean_error"] == pytest.approx(float(err_c.mean()), rel=1e-5)
        assert row["corrected_n_samples"] == err_c.numel()
    # the 1 cm shift of the set-point must show up as a larger error than the plain controller's
    assert rows[0]["corrected_mean_error"] > rows[0]["pid_mean_error"] + 0.003
    table = closed_loop_table(rows)
    assert table.count("\n") == 3 and "| heavy |" in table


def test_bad_condition():
    with pytest.raises(ValueError, match="mass_scale"):
        Condition("bad", mass_scale=0.0)


def test_unreachable_condition_is_skipped(setup):
    dyn, _ = setup
    far = [Circle(center=(0.0, 0.5, 0.0), radius=0.05, period=4.0)]  # 0.55 m: out of reach when 20 % shorter
    rows = compare_closed_loop(
        shift,
        dyn,
        make_pid,
        far,
        0.2,
        DT,
        SAMPLE_DT,
        conditions=[Condition("short", length_scale=0.8), Condition("nominal")],
    )
    assert "skipped" in rows[0] and "reach" in rows[0]["skipped"]
    assert rows[1]["condition"] == "nominal" and "pid_mean_error" in rows[1]
    assert "not run" in closed_loop_table(rows)
