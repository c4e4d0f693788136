"""scripts/diagnostics/model_based_precision.py: each critic's argmax found for that critic (critics made
linear in the action, so each maximum is a known vertex of the torque box), and the whole report
on a tiny trained run."""

import pytest
import torch

from snake_rl.agents import Agent
from snake_rl.config import compose
from snake_rl.tasks import get_task
from snake_rl.training import train
from tests.scripts import load_script
from tests.tiny import TINY_MODEL_BASED

pytestmark = pytest.mark.usefixtures("one_torch_thread")
precision = load_script("diagnostics/model_based_precision")
#: The sign of dQ/da per critic (rows) and torque coordinate (columns): a different vertex each.
SIGNS = torch.tensor([[1.0, 1.0, 1.0, 1.0], [-1.0, 1.0, -1.0, 1.0], [1.0, -1.0, -1.0, 1.0], [-1.0, -1.0, -1.0, -1.0]])


def _linear_critics(agent: Agent) -> None:
    """Critic k: h = relu(10 + W_a a) with every W_a row 0.01 * SIGNS[k] (the ReLU never cuts for
    |a| <= 0.5), Q = sum(h): dQ/da = 0.01 * width * SIGNS[k], maximised at the box vertex of those signs."""
    p = agent.loss.qvalue_network_params
    k, width, _ = p["module", "action_path", "weight"].shape
    with torch.no_grad():
        p["module", "obs_path", "2", "weight"].zero_()
        p["module", "obs_path", "2", "bias"].fill_(10.0)
        p["module", "action_path", "weight"].copy_(0.01 * SIGNS[:k, None, :].expand(k, width, 4))
        p["module", "action_path", "bias"].zero_()
        p["module", "head", "1", "weight"].fill_(1.0)
        p["module", "head", "1", "bias"].zero_()


def test_each_critic_argmax_is_its_own_vertex():
    cfg = compose(TINY_MODEL_BASED)
    env = get_task(cfg.env.kind).make_env(cfg.env, 1, seed=0)
    agent = Agent(cfg, 8, env.action_spec_unbatched)
    assert cfg.agent.num_qvalue_nets == 4
    _linear_critics(agent)
    low, high = agent.action_spec.space.low, agent.action_spec.space.high
    got = precision.critic_argmaxes(agent, torch.zeros(1, 8), torch.zeros(1, 4), steps=200)
    assert len(got) == 4
    for k, a in enumerate(got):
        assert torch.equal(a, torch.where(SIGNS[k] > 0, high, low)), k


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("run")
    train(compose(TINY_MODEL_BASED), str(d))
    return d


def test_report_on_a_trained_run(run, capsys):
    precision.main([str(run), "--starts", "4", "--steps", "10", "--argmax-steps", "3"])
    out = capsys.readouterr().out
    assert "4 starts (seed 7), 10 greedy steps" in out
    for line in ("end state: mean |q|", "chatter (last 40 steps)", "holding torque error", "critic: Q(s*, mu)"):
        assert line in out
    assert [f"argmax_a Q_{k}(0, a)" in out for k in range(5)] == [True, True, True, True, False]
