"""The PID + gravity baseline of the model-based task: integral action removes the constant-
disturbance offset PD + gravity leaves, the integral restarts per episode, anti-windup bounds it."""

import pytest
import torch

from snake_rl.config import compose
from snake_rl.controllers.regulators import PD_KD, PD_KP, PDGravity, PIDGravity
from snake_rl.tasks import TASKS, eval_seed
from snake_rl.tasks.snake_arm import pd_gravity_policy, pid_gravity_policy

TASK = TASKS["snake_arm"]
pytestmark = pytest.mark.usefixtures("one_torch_thread")  # tests/conftest.py


def _module(cfg, **kw) -> PIDGravity:
    return pid_gravity_policy(cfg, **kw).module


def test_integral_action_removes_the_constant_disturbance_offset():
    """1 N m on every coordinate: PD + gravity settles at about 1 / kp off the target, PID at 0."""
    cfg = compose(["+experiment=model_based_disturbed", "train.eval_envs=4"])
    seed = eval_seed(cfg)
    pd = TASK.evaluate(pd_gravity_policy(cfg), cfg, torch.device("cpu"), seed)
    pid = TASK.evaluate(pid_gravity_policy(cfg), cfg, torch.device("cpu"), seed)
    assert pd["final_q"] > 0.1 and pd["settled_frac"] == 0
    assert pid["final_q"] < 0.01 and pid["settled_frac"] == 1
    assert pid["eval_reward"] > pd["eval_reward"]


def test_without_integral_gain_it_is_pd_gravity():
    cfg = compose(["+experiment=model_based"])
    pid, pd = _module(cfg, kp=PD_KP, kd=PD_KD, ki=0.0), pd_gravity_policy(cfg).module
    assert isinstance(pd, PDGravity) and not isinstance(pd, PIDGravity)
    q, qd = torch.randn(5, 4), torch.randn(5, 4)
    for _ in range(3):
        assert torch.equal(pid(q, qd, torch.zeros(5, 1, dtype=torch.bool)), pd(q, qd))


def test_integral_restarts_on_is_init_and_on_a_new_batch_shape():
    cfg = compose(["+experiment=model_based"])
    pid = _module(cfg)
    q, qd = torch.full((2, 4), 0.1), torch.zeros(2, 4)
    init, cont = torch.ones(2, 1, dtype=torch.bool), torch.zeros(2, 1, dtype=torch.bool)
    first = pid(q, qd, init)
    later = pid(q, qd, cont)
    assert not torch.allclose(first, later)  # the integral of e = 0.1 rad acts on the second step
    assert torch.equal(pid(q, qd, torch.tensor([[True], [False]]))[0], first[0])  # row 0 restarted
    assert torch.equal(pid(q[:1], qd[:1], cont[:1]), first[:1])  # a new batch shape starts from zero
    pid.reset()
    assert torch.equal(pid(q, qd, cont), first)


def test_anti_windup_bounds_the_integral_term():
    cfg = compose(["+experiment=model_based"])
    pid = _module(cfg, ki=8.0)
    q, qd, cont = torch.full((1, 4), 1.0), torch.zeros(1, 4), torch.zeros(1, 1, dtype=torch.bool)
    for _ in range(500):  # 25 s of a 1 rad error: unbounded, ki z would reach 200 N m
        pid(q, qd, cont)
    assert float((pid.ki * pid.integral).abs().max()) == pytest.approx(pid.i_limit * float(pid.tau_max.max()))


@pytest.mark.parametrize("field, value", [("ki", -1.0), ("dt", 0.0), ("i_limit", -0.1)])
def test_bad_gains_name_the_field(field, value):
    pid = _module(compose(["+experiment=model_based"]))
    kw = {"ki": 1.0, "dt": 0.05, "i_limit": 0.5, field: value}
    with pytest.raises(ValueError, match=f"PIDGravity.{field}"):
        PIDGravity(pid.dynamics, 0.0, pid.tau_max, **kw)
