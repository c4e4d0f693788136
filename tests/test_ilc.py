"""Iterative learning control of the set-point removes a robot's repeatable error on a repeated path."""

import pytest
import torch

from snake_rl.controllers import PID
from snake_rl.controllers.ilc import ILCConfig, SetpointILC
from snake_rl.controllers.plant import Plant, PlantConfig, only
from snake_rl.dynamics import SnakeDynamics, SnakeParams
from snake_rl.evaluation.tracking import calibrated_setpoint, compare_methods, run_ilc
from snake_rl.trajectories import Circle


def test_ilc_learns_the_offsets_of_a_repeated_path():
    torch.set_num_threads(1)
    nominal = SnakeParams(n_links=2, link_length=0.3, link_mass=0.5)
    dyn = SnakeDynamics(nominal)
    cfg = only(PlantConfig(encoder_offset=0.05), "encoder offsets")  # a large repeatable kinematic error
    trs = [Circle(center=(0.0, 0.35, 0.0), radius=0.1, period=20.0)]
    res = run_ilc(
        dyn,
        lambda n: Plant(cfg, nominal, 1),
        lambda m: PID(m.n_dof, model=m, dt=0.01),
        trs,
        2.0,
        0.01,
        0.1,
        ILCConfig(gain=0.8, lead=1, iterations=3),
    )
    errs = [r["mean_error"] for r in res]
    assert len(errs) == 4 and errs[0] > 0.005  # the offsets put the tip centimetres off
    assert errs[-1] < 0.3 * errs[0], errs
    assert errs[1] < 0.5 * errs[0], errs


def test_ilc_update_and_bad_config():
    ilc = SetpointILC(1, 3, 1.0, ILCConfig(gain=0.5, lead=1))
    x_des = torch.zeros(1, 3, 3, dtype=torch.float64)
    x_meas = torch.arange(9, dtype=torch.float64).reshape(1, 3, 3)
    ilc.update(x_meas, x_des)
    assert torch.equal(ilc.u[0, 0], -0.5 * x_meas[0, 1]) and torch.equal(ilc.u[0, 2], -0.5 * x_meas[0, 2])
    assert torch.equal(ilc(1.0, None, torch.zeros(1, 3, dtype=torch.float64)), ilc.u[:, 1])
    with pytest.raises(ValueError, match="ilc.gain"):
        ILCConfig(gain=2.5).validate()
    with pytest.raises(ValueError, match="ILC update"):
        ilc.update(x_meas[:, :2], x_des[:, :2])


def test_calibrated_setpoint_method_reads_the_plant():
    """compare_methods hands a method the plant's reading: a calibrated set-point with the true offsets
    beats the plain controller on a robot with encoder offsets."""
    torch.set_num_threads(1)
    nominal = SnakeParams(n_links=2, link_length=0.3, link_mass=0.5)
    dyn = SnakeDynamics(nominal, dtype=torch.float64)
    cfg = only(PlantConfig(encoder_offset=0.05), "encoder offsets")
    offset = Plant(cfg, nominal, 1).encoder_offset[0]
    from snake_rl.controllers.calibration import CalibratedModel

    model = CalibratedModel(dyn, offset, dyn.lengths.reshape(-1))
    trs = [Circle(center=(0.0, 0.35, 0.0), radius=0.1, period=20.0)]
    res = compare_methods(
        {"pid": None, "calibrated": calibrated_setpoint(model)},
        dyn,
        lambda n: Plant(cfg, nominal, 1),
        lambda m: PID(m.n_dof, model=m, dt=0.01),
        trs,
        2.0,
        0.01,
        0.1,
    )
    m = res["methods"]
    assert m["calibrated"]["mean_error"] < 0.2 * m["pid"]["mean_error"], m
