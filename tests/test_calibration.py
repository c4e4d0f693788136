"""Least-squares kinematic calibration recovers a realistic robot's offsets, lengths and compliance."""

import pytest
import torch

from snake_rl.controllers.calibration import CalibrationConfig, calibrate
from snake_rl.controllers.plant import Plant, PlantConfig
from snake_rl.dynamics import SnakeDynamics, SnakeParams


@pytest.fixture(scope="module")
def robot_data():
    torch.set_num_threads(1)
    nominal = SnakeParams(n_links=3, link_length=0.3, link_mass=0.3)
    plant = Plant(PlantConfig(tracker_noise=0.0, link_length_error=2e-3), nominal, seed=4)
    q = 0.4 * torch.randn(120, 6, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    plant.reset(q, 0.01)  # at rest under gravity: compliance and backlash deflect the links
    return SnakeDynamics(nominal, dtype=torch.float64), plant, q, plant.tip_position()


def test_calibration_recovers_the_robot(robot_data):
    dyn, plant, q, x = robot_data
    model = calibrate(dyn, q[:80], x[:80])
    before = (dyn.tip_position(q[80:]) - x[80:]).norm(dim=-1).mean()
    after = (model.tip(q[80:]) - x[80:]).norm(dim=-1).mean()
    assert after < 0.02 * before, (float(before), float(after))
    truth = plant.true_parameters()
    truth = truth[0] if isinstance(truth, list) else truth
    assert torch.allclose(model.offset, torch.tensor(truth["encoder_offset"], dtype=torch.float64), atol=2e-4)
    assert torch.allclose(model.lengths, torch.tensor(truth["link_length"], dtype=torch.float64), atol=5e-5)
    assert model.compliance == pytest.approx(1.0 / PlantConfig().joint_stiffness, rel=0.1)
    assert model.rms_after < 0.05 * model.rms_before
    # the set-point that puts the calibrated tip on x_des: x_des - d(q)
    x_des = x[:3]
    assert torch.allclose(model.setpoint(x_des, q[:3]), x_des - (model.tip(q[:3]) - dyn.tip_position(q[:3])))


def test_bad_calibration_inputs(robot_data):
    dyn, _, q, x = robot_data
    with pytest.raises(ValueError, match="calibration.iterations"):
        calibrate(dyn, q, x, CalibrationConfig(iterations=0))
    with pytest.raises(ValueError, match="matching"):
        calibrate(dyn, q[:5], x[:4])
