"""Replay metrics of a residual corrector on the held-out rows of its residual log, without a
simulator: the offsets' distance from the logged ones, and the next error an ARX response model of
the train rows predicts under each (``python -m snake_rl.evaluation.offline RUN_DIR``)."""

import json

import pytest
import torch
from tensordict import TensorDict

from snake_rl.data.residual_log import build_residual_log, load_residual_log
from snake_rl.evaluation.logged import RESIDUAL_REPLAY_NOTE, residual_replay
from tests.test_residual_log import TINY_LOG, _offline, tiny_db  # noqa: F401  (tiny_db: a fixture)

pytestmark = pytest.mark.usefixtures("one_torch_thread")

L = 2  # look-ahead samples of the synthetic log
BOUND, SCALE = 0.03, 0.01
#: The synthetic response: e_next = A_DIAG e + B_DIAG u (errors in feature_scale units, u in bound units).
A_DIAG, B_DIAG = 0.5, 0.8


def synthetic_log(n_rows=4, per_row=60, seed=0):
    """Transitions of the log layout whose next error is exactly ``A e + B u`` (no noise)."""
    g = torch.Generator().manual_seed(seed)
    n = n_rows * per_row
    obs = torch.randn(n, 9 + 3 * L, generator=g, dtype=torch.float64) * 0.5
    u = (torch.rand(n, 3, generator=g, dtype=torch.float64) * 2 - 1) * 0.9
    err = slice(3 + 3 * L, 6 + 3 * L)
    nxt = torch.randn(n, 9 + 3 * L, generator=g, dtype=torch.float64)
    nxt[:, err] = A_DIAG * obs[:, err] + B_DIAG * u
    return TensorDict(
        {
            "observation": obs,
            "action": u,
            "next": {"observation": nxt},
            "trajectory_id": torch.arange(n_rows).repeat_interleave(per_row),
        },
        batch_size=[n],
    )


def replay(td, actor, train=(0, 1, 2), held=(3,)):
    """:func:`residual_replay` of ``actor`` (observation -> action) on ``td``."""
    return residual_replay(td, actor, train, held, offset_bound=BOUND, feature_scale=SCALE, ridge=0.0)


def test_a_zero_corrector_is_as_far_as_the_logged_offsets_and_the_model_is_exact():
    td = synthetic_log()
    got = replay(td, lambda o: torch.zeros(o.shape[0], 3))
    held = td[td.get("trajectory_id") == 3]
    u = held.get("action") * BOUND
    assert got["heldout_transitions"] == 60 and got["train_transitions"] == 180
    assert got["offsets"]["distance_mean_m"] == pytest.approx(float(u.norm(dim=-1).mean()), rel=1e-6)
    assert got["offsets"]["distance_max_m"] == pytest.approx(float(u.norm(dim=-1).max()), rel=1e-6)
    assert got["offsets"]["logged_rms_m"] == pytest.approx(float(u.norm(dim=-1).pow(2).mean().sqrt()), rel=1e-6)
    assert got["offsets"]["learned_rms_m"] == 0.0
    r = got["response_model"]
    assert r["fitted_on"] == "train rows" and r["heldout_one_step_error_mean_m"] < 1e-9  # the exact linear response
    e = held.get("observation")[:, 3 + 3 * L : 6 + 3 * L]
    logged_next = float((held.get(("next", "observation"))[:, 3 + 3 * L : 6 + 3 * L] * SCALE).norm(dim=-1).mean())
    assert r["heldout_logged_next_error_mean_m"] == pytest.approx(logged_next, rel=1e-9)
    p = got["predicted_next_error"]
    assert p["logged_offset_m"] == pytest.approx(logged_next, rel=1e-6)
    assert p["learned_offset_m"] == pytest.approx(float((A_DIAG * e * SCALE).norm(dim=-1).mean()), rel=1e-6)
    assert got["per_row"]["3"]["transitions"] == 60 and got["statement"] == RESIDUAL_REPLAY_NOTE


def test_the_deadbeat_corrector_is_predicted_to_cancel_the_error():
    err = slice(3 + 3 * L, 6 + 3 * L)
    got = replay(synthetic_log(), lambda o: (-A_DIAG / B_DIAG * o[:, err]).clamp(-1, 1))
    p = got["predicted_next_error"]
    assert p["learned_offset_m"] < 0.2 * p["logged_offset_m"] and p["ratio"] == pytest.approx(
        p["learned_offset_m"] / p["logged_offset_m"]
    )
    # an action beyond the box is applied as the env applies it: clipped to the bound
    far = replay(synthetic_log(), lambda o: torch.full((o.shape[0], 3), 5.0))
    assert far["offsets"]["learned_rms_m"] == pytest.approx(BOUND * 3**0.5)


def test_the_model_sees_only_the_train_rows():
    td = synthetic_log()
    err = slice(3 + 3 * L, 6 + 3 * L)
    nxt = td.get(("next", "observation")).clone()
    held = td.get("trajectory_id") == 3
    nxt[held, err] += 1.0  # the held-out rows answer otherwise: the model of the train rows misses by 1 unit
    td.set(("next", "observation"), nxt)
    got = replay(td, lambda o: torch.zeros(o.shape[0], 3))
    assert got["response_model"]["heldout_one_step_error_mean_m"] == pytest.approx(3**0.5 * SCALE, rel=1e-6)
    assert (
        replay(td, lambda o: torch.zeros(o.shape[0], 3), train=(0, 1, 2, 3))["response_model"][
            "heldout_one_step_error_mean_m"
        ]
        > 1e-3
    )  # fitted on all rows it no longer fits either part exactly


def test_rows_without_transitions_are_skipped_with_the_reason():
    got = replay(synthetic_log(n_rows=3), lambda o: torch.zeros(o.shape[0], 3), train=(0, 1), held=(5,))
    assert "skipped" in got and "[0, 1, 2]" in got["skipped"]


@pytest.fixture(scope="module")
def replay_log(tiny_db, tmp_path_factory):  # noqa: F811
    """A tiny simulated log of 8 episodes over the pool of 4 (the circle and 3 drawn; rows 0, 1 and 3 drawn)."""
    out = tmp_path_factory.mktemp("replay") / "log"
    return build_residual_log(
        {**TINY_LOG, "num_envs": 4, "budget_minutes": 8 * 4 * 0.1 / 60, "database": str(tiny_db), "out": str(out)}
    )


@pytest.mark.parametrize("agent", [["agent=mpc"], ["agent=iql", "agent.batch_size=8"]], ids=["mpc", "iql"])
def test_an_offline_run_is_scored_on_its_logs_held_out_rows(tiny_db, replay_log, tmp_path, agent):  # noqa: F811
    from snake_rl.evaluation.offline import main as offline_main
    from snake_rl.training import train

    cfg = _offline(tiny_db, replay_log, *agent, "env.heldout_trajectories=[-1]")
    train(cfg, str(tmp_path / "run"))
    out = offline_main([str(tmp_path / "run")])
    res = json.loads(out.with_suffix(".json").read_text())
    m = res["method"]
    log = load_residual_log(replay_log).transitions
    held = log[log.get("trajectory_id") == 3]
    assert m["log_rows"] == 4 and m["train_rows"] == [0, 1, 2] and m["heldout_rows"] == [3]  # the circle and 3 drawn
    assert m["heldout_transitions"] == held.shape[0] > 0
    assert m["learner_data"].startswith("every transition of this log")
    logged_error = float(held.get(("next", "error")).to(torch.float64).mean())
    assert m["response_model"]["heldout_logged_next_error_mean_m"] == pytest.approx(logged_error, rel=1e-5)
    assert 0 < m["offsets"]["distance_mean_m"] <= m["offsets"]["distance_max_m"] <= 2 * 3**0.5 * 0.03
    assert m["predicted_next_error"]["ratio"] > 0 and res["note"] and m["statement"] == RESIDUAL_REPLAY_NOTE
    text = out.read_text()
    assert "Replay numbers" in text and "needs the robot" in text and "| all |" in text
    # the score of another log of the same MDP (--log)
    other = offline_main([str(tmp_path / "run"), "--log", str(replay_log), "--out", str(tmp_path / "o.md")])
    again = json.loads(other.with_suffix(".json").read_text())["method"]
    assert again["log"] == str(replay_log)
    assert again["offsets"] == m["offsets"]  # the same offsets each time
