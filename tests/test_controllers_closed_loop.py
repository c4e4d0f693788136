"""Closed-loop simulation: tracking of the paper circle on the 10-link arm, set-points, disturbances."""

import math

import pytest
import torch

from snake_rl.controllers import PID, ComputedTorque, ControllerStack, closed_loop, tracking_errors, wrong_model
from snake_rl.controllers.tuning import default_fwa_bpnn_pid
from snake_rl.dynamics import SnakeDynamics, SnakeParams
from snake_rl.trajectories import Circle, Waypoints

ARM10 = SnakeParams(n_links=10, link_length=0.1, link_mass=0.1)
ARM2 = SnakeParams(n_links=2, link_length=0.3, link_mass=0.5)
# Tracking bounds on the paper circle over the first 1.5 s, sampled every 0.1 s: the start transient of an
# arm at rest on a moving reference dominates (docs/controllers.md has the measured 10 s and 100 s errors).
MEAN_BOUND = 1e-3
MAX_BOUND = 2e-3


ROWS = ("pid", "fwa_bpnn_pid", "ct", "ct_wrong")


@pytest.fixture(scope="module")
def arm10():
    return SnakeDynamics(ARM10)


@pytest.fixture(scope="module")
def circle_run(arm10):
    """One 1.5 s batch on the paper circle: PID, FWA-BPNN-PID, computed torque (exact / 20 % wrong model)."""
    fwa, tuned = default_fwa_bpnn_pid(arm10)
    ctrls = [PID(20, model=arm10), fwa, ComputedTorque(arm10), ComputedTorque(wrong_model(ARM10, 1.2))]
    td = closed_loop(arm10, ControllerStack(ctrls), Circle(), 1.5, sample_dt=0.1, batch_size=len(ctrls))
    return td, tracking_errors(td), tuned


def test_closed_loop_record(arm10, circle_run):
    td, _, _ = circle_run
    c = Circle()
    assert td.batch_size == torch.Size([4, 16])
    torch.testing.assert_close(td["t"][0], torch.arange(16, dtype=torch.float64) * 0.1)
    torch.testing.assert_close(td["x_des"][0], c.positions(td["t"][0]))
    torch.testing.assert_close(td["x_set"], td["x_des"])
    assert float((td["x_tip"][:, 0] - td["x_des"][:, 0]).norm(dim=-1).max()) < 1e-6  # starts on the trajectory
    torch.testing.assert_close(td["x_tip"], arm10.tip_position(td["q"]))
    assert float(td["torque"].abs().max()) <= 10.0


@pytest.mark.parametrize("row", ["pid", "fwa_bpnn_pid"])
def test_pid_and_fwa_bpnn_pid_track_paper_circle(circle_run, row):
    _, err, tuned = circle_run
    i = ROWS.index(row)
    assert float(err["mean"][i]) < MEAN_BOUND and float(err["max"][i]) < MAX_BOUND
    assert tuned.fitness <= tuned.baseline_fitness


def test_computed_torque_exact_model_beats_wrong_model(circle_run):
    _, err, _ = circle_run
    exact, wrong = float(err["mean"][ROWS.index("ct")]), float(err["mean"][ROWS.index("ct_wrong")])
    assert exact < 3e-4
    assert wrong > 10 * exact


def test_stacked_rows_equal_separate_runs():
    dyn = SnakeDynamics(ARM2, integrator="semi_implicit_euler")
    c = Circle(center=(0.0, 0.35, 0.0), radius=0.1, period=5.0)
    a, b = PID(4, model=dyn), ComputedTorque(dyn, kp=50.0, kd=10.0)
    both = closed_loop(dyn, ControllerStack([a, b]), c, 0.3, sample_dt=0.1, batch_size=2)
    alone = closed_loop(dyn, ComputedTorque(dyn, kp=50.0, kd=10.0), c, 0.3, sample_dt=0.1)
    torch.testing.assert_close(both["q"][1:], alone["q"])
    with pytest.raises(ValueError, match="sum"):
        closed_loop(dyn, ControllerStack([a, b]), c, 0.3, sample_dt=0.1, batch_size=3)


def test_setpoint_fn_moves_the_tracked_target():
    dyn = SnakeDynamics(ARM2, integrator="semi_implicit_euler")  # cheap plant: these tests are not about accuracy
    c = Circle(center=(0.0, 0.35, 0.0), radius=0.1, period=20.0)
    offset = torch.tensor([0.0, 0.03, 0.0], dtype=torch.float64)
    seen = []

    def fn(t, x_meas, x_des):
        seen.append(t)
        return x_des + offset

    td = closed_loop(dyn, PID(4, model=dyn), c, 1.5, sample_dt=0.5, setpoint_fn=fn)
    assert seen == [0.0, 0.5, 1.0, 1.5]
    torch.testing.assert_close(td["x_set"], td["x_des"] + offset)
    final = td[:, -1]
    assert float((final["x_tip"] - final["x_set"]).norm()) < 2e-3
    assert float((final["x_tip"] - final["x_des"]).norm()) == pytest.approx(0.03, abs=3e-3)
    # hold the value: the tip goes to a fixed point and stays
    point = torch.tensor([[0.12, 0.37, 0.02]], dtype=torch.float64)
    td = closed_loop(
        dyn, PID(4, model=dyn), c, 1.5, sample_dt=0.5, setpoint_fn=lambda t, xm, xd: point, setpoint_hold="value"
    )
    assert float((td["x_tip"][0, -1] - point[0]).norm()) < 2e-3
    with pytest.raises(ValueError, match="setpoint_fn must return"):
        closed_loop(dyn, PID(4, model=dyn), c, 1.0, setpoint_fn=lambda t, xm, xd: point[0])


def test_constant_disturbance_gives_the_predicted_steady_error():
    """Computed torque without integral: H qdd = H v + d at rest gives q - q_ref = H^-1 d / Kp."""
    dyn = SnakeDynamics(ARM2, integrator="semi_implicit_euler")  # cheap plant: these tests are not about accuracy
    p = torch.tensor([0.4, 0.3, 0.0], dtype=torch.float64)
    hold = Waypoints([p, p], segment_time=1.0)
    # on the pitch coordinates: the yaw of a link in line with the previous yaw axis moves no mass, and
    # a torque there meets only the 1e-3 kg m^2 armature (see docs/controllers.md)
    d = torch.tensor([0.0, 0.3, 0.0, 0.3], dtype=torch.float64)
    td = closed_loop(dyn, ComputedTorque(dyn, kp=100.0, kd=20.0), hold, 1.5, sample_dt=0.5, tau_dist=d)
    q = td["q"][0, -1]
    predicted = torch.linalg.solve(dyn.mass_matrix(q), d) / 100.0
    torch.testing.assert_close(q - td["q_ref"][0, -1], predicted, atol=2e-4, rtol=0.02)
    # PID with integral action rejects it
    td = closed_loop(dyn, PID(4, model=dyn), hold, 2.0, sample_dt=0.5, tau_dist=d)
    assert float((td["x_tip"][0, -1] - p).norm()) < 2e-3


def test_sensor_noise_is_on_the_measurement_only():
    dyn = SnakeDynamics(ARM2, integrator="semi_implicit_euler")  # cheap plant: these tests are not about accuracy
    c = Circle(center=(0.0, 0.35, 0.0), radius=0.1, period=20.0)
    runs = [
        closed_loop(
            dyn,
            PID(4, model=dyn),
            c,
            0.5,
            sample_dt=0.01,
            sensor_noise=0.01,
            batch_size=8,
            generator=torch.Generator().manual_seed(5),
        )
        for _ in range(2)
    ]
    noise = runs[0]["x_meas"] - runs[0]["x_tip"]  # 8 x 51 x 3 draws: the std estimate is within 2 % (1 sigma)
    assert float(noise.std()) == pytest.approx(0.01, rel=0.08)
    assert abs(float(noise.mean())) < 0.001
    torch.testing.assert_close(runs[0]["x_meas"], runs[1]["x_meas"])  # seeded
    clean = closed_loop(dyn, PID(4, model=dyn), c, 0.5, sample_dt=0.01, batch_size=8)
    torch.testing.assert_close(clean["x_tip"], runs[0]["x_tip"])  # the controller never saw the noise


def test_bad_arguments_are_rejected_before_simulating():
    dyn = SnakeDynamics(ARM2, integrator="semi_implicit_euler")  # cheap plant: these tests are not about accuracy
    c = Circle(center=(0.0, 0.35, 0.0), radius=0.1, period=20.0)
    with pytest.raises(ValueError, match="controller.dt"):
        closed_loop(dyn, PID(4, dt=0.02), c, 1.0)
    with pytest.raises(ValueError, match="duration"):
        closed_loop(dyn, PID(4), c, 1.05, sample_dt=0.1)
    with pytest.raises(ValueError, match="not reachable"):
        closed_loop(dyn, PID(4), Circle(), 1.0)  # the paper circle is out of the 0.6 m arm's reach
    with pytest.raises(ValueError, match="sensor_noise"):
        closed_loop(dyn, PID(4), c, 1.0, sensor_noise=-1.0)
    assert math.isfinite(float(tracking_errors(closed_loop(dyn, PID(4, model=dyn), c, 0.1, sample_dt=0.05))["mean"][0]))
