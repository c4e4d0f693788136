"""The model-based task's fair comparison: the named start sets and their separation, the LQR's
Riccati solution, the open-loop optimiser on a problem with a known optimum, the exact-model step
Jacobians, and the tuning code reading the selection set only."""

import re

import numpy as np
import pytest
import torch

from snake_rl.config import compose
from snake_rl.controllers.optimal import adjoint_cost_gradient, dlqr, optimise_torques
from snake_rl.errors import ConfigError
from snake_rl.evaluation.start_sets import START_SETS, start_set, start_set_spec, tuning_set
from snake_rl.tasks import TASKS
from tests.scripts import SCRIPTS, load_script

pytestmark = pytest.mark.usefixtures("one_torch_thread")  # tests/conftest.py
scipy = pytest.importorskip("scipy")  # the [test] extras have it; the peers' searches need it

SHORT = ["+experiment=model_based", "env.max_steps=20"]


# ----------------------------------------------------------------------------- start sets
def test_start_sets_are_named_fixed_and_apart():
    sel, test = start_set_spec("selection"), start_set_spec("test")
    assert (sel.seed, sel.size) == (7, 256)  # the comparison starts every earlier number used
    assert test.size >= 4096 and test.seed != sel.seed
    with pytest.raises(ConfigError, match="start set must be one of selection, test"):
        start_set_spec("train")
    with pytest.raises(ConfigError, match="a prefix must be 1..256"):
        sel.take(257)


def test_start_set_is_what_the_evaluator_draws_and_a_prefix_is_the_sets_first_rows():
    cfg = compose(SHORT)
    q, qd = start_set("selection", cfg.env, 5)
    env = TASKS["snake_arm"].make_env(cfg.env, 5, seed=7)
    td = env.reset()  # what greedy_rollout's reset draws
    assert torch.equal(q, td["q"]) and torch.equal(qd, td["qd"])
    q_all, _ = start_set("selection", cfg.env)
    assert q_all.shape == (256, 4) and torch.equal(q_all[:5], q)
    q_test, _ = start_set("test", cfg.env, 5)
    assert not torch.allclose(q_test, q)


def test_tuning_code_refuses_the_test_set():
    assert tuning_set("selection").seed == 7
    with pytest.raises(ConfigError, match="held out"):
        tuning_set("test")


def test_no_tuning_or_selection_script_reads_the_test_set():
    """Only the scoring scripts may name the test set; no script hard-codes its seed."""
    seed = str(START_SETS["test"][0])
    scoring = {"model_based_baselines.py"}  # it tunes through tuning_set and scores the test set
    pattern = re.compile(r"""(starts[-_]set[ =]+["']?test|start_set(_spec)?\(\s*["']test)""")
    for path in sorted(SCRIPTS.rglob("*")):
        if path.suffix not in (".py", ".sh") or path.name in scoring:
            continue
        text = path.read_text()
        assert not pattern.search(text), f"{path.relative_to(SCRIPTS)} reads the test start set"
        assert not re.search(rf"\b{seed}\b", text), f"{path.relative_to(SCRIPTS)} names the test seed {seed}"


def test_the_searches_read_only_the_selection_set(monkeypatch):
    """Run every search of scripts/model_based_baselines.py (tiny grids, a stub evaluator) and
    record the sets they score on."""
    mb = load_script("model_based_baselines")
    seen = []

    def fake_score(policy, cfg, set_name, n=None):
        seen.append(set_name)
        return {"eval_reward": -float(len(seen))}

    monkeypatch.setattr(mb, "score", fake_score)
    monkeypatch.setattr(mb, "PD_GRID", {"kp": (4.0, 8.0, 2), "kd": (1.0, 2.0, 1)})
    monkeypatch.setattr(mb, "CT_GRID", {"kp": (9.0, 25.0, 1), "kd": (5.0, 10.0, 1)})
    monkeypatch.setattr(mb, "LQR_RHO", (0.1,))
    monkeypatch.setattr(mb, "NM_EVALS", {"pd": 4, "pd_axes": 6, "pid": 5, "ct": 4})
    cfg = compose(SHORT)
    gains = mb.tune(cfg, mb.Nominal(cfg))
    assert set(seen) == {"selection"} and len(seen) >= 10
    assert set(gains) == {"pd_gravity", "pid_gravity", "computed_torque", "lqr"}


# ----------------------------------------------------------------------------- LQR
def test_dlqr_is_the_riccati_solution_of_a_linear_toy_system():
    rng = np.random.default_rng(0)
    dt = 0.05
    # two unstable pendulums (q'' = q + u), discretised: the Riccati solution is not trivial
    A = np.kron(np.eye(2), np.array([[1.0, dt], [dt, 1.0]]))
    B = np.kron(np.eye(2), np.array([[0.5 * dt * dt], [dt]])) + 0.01 * rng.standard_normal((4, 2))
    Q = np.diag([7.0, 1.0, 7.0, 1.0])
    R = np.diag([0.04, 0.1])
    K, P = dlqr(A, B, Q, R)
    P_ref = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K_ref = np.linalg.solve(R + B.T @ P_ref @ B, B.T @ P_ref @ A)
    np.testing.assert_allclose(P, P_ref, rtol=1e-8)
    np.testing.assert_allclose(K, K_ref, rtol=1e-8)
    assert np.abs(np.linalg.eigvals(A - B @ K)).max() < 1  # stabilising


# ----------------------------------------------------------------------------- the optimiser
def test_open_loop_optimiser_finds_the_known_optimum_of_a_one_link_problem():
    """A 1-link arm linearised at its target (q'' = -c qd + u / I, discretised exactly to first
    order): the episode cost is a linear least-squares problem in the torques, so its optimum is
    numpy's lstsq solution. The optimiser, started from zero torque, reaches it."""
    dt, T, I, c = 0.05, 40, 0.2, 0.5
    A = np.array([[1.0, dt], [0.0, 1.0 - c * dt]])
    Bm = np.array([[0.5 * dt * dt / I], [dt / I]])
    w_q, w_qd, tau_max = 7.0, 1.0, np.array([50.0])
    x0 = np.array([0.3, 0.0])

    def rollout(x, taus):
        X = [np.asarray(x, dtype=float)]
        for k in range(taus.shape[0]):
            X.append(A @ X[-1] + Bm @ taus[k])
        n = taus.shape[0]
        return np.array(X), np.repeat(A[None], n, 0), np.repeat(Bm[None], n, 0)

    # x_k = A^k x0 + sum_j A^(k-1-j) B u_j; cost = |W (M x0 + N u)|^2 for k = 1..T
    W = np.sqrt(np.array([w_q, w_qd]))
    M = np.concatenate([W[:, None] * np.linalg.matrix_power(A, k) @ x0[:, None] for k in range(1, T + 1)])
    N = np.zeros((2 * T, T))
    for k in range(1, T + 1):
        for j in range(k):
            N[2 * (k - 1) : 2 * k, j] = (W[:, None] * np.linalg.matrix_power(A, k - 1 - j) @ Bm)[:, 0]
    u_star = np.linalg.lstsq(N, -M[:, 0], rcond=None)[0]
    best = float(np.sum((M[:, 0] + N @ u_star) ** 2))
    X, Fx, Fu = rollout(x0, u_star[:, None])
    assert adjoint_cost_gradient(X, Fx, Fu, w_q, w_qd, np.zeros(1), wrap=False)[0] == pytest.approx(best, rel=1e-9)
    taus, cost, _ = optimise_torques(
        rollout, x0, np.zeros((T, 1)), tau_max, w_q, w_qd, np.zeros(1), max_iter=500, wrap=False
    )
    start = adjoint_cost_gradient(*rollout(x0, np.zeros((T, 1))), w_q, w_qd, np.zeros(1), wrap=False)[0]
    assert cost == pytest.approx(best, rel=1e-5) and cost < 0.5 * start
    np.testing.assert_allclose(taus[:, 0], u_star, atol=1e-2 * np.abs(u_star).max())


def test_exact_model_jacobians_and_gradient():
    """The complex-step rollout follows the env's closed-form step to rounding, and the adjoint
    gradient matches central differences of the cost."""
    from snake_rl.controllers.optimal import ArmRollout
    from snake_rl.dynamics import SnakeDynamics
    from snake_rl.envs.config import SnakeArmConfig

    c = SnakeArmConfig()
    ro = ArmRollout(c.params(), c.dt, c.substeps)
    rng = np.random.default_rng(1)
    x0 = np.concatenate([rng.uniform(-1, 1, 4), np.zeros(4)])
    taus = rng.uniform(-3, 3, (12, 4))
    X, Fx, Fu = ro(x0, taus)
    ref = SnakeDynamics(c.params(), dtype=torch.float64, substeps=c.substeps, algorithm="closed_form")
    q, qd = torch.tensor(x0[None, :4]), torch.tensor(x0[None, 4:])
    for k in range(12):
        q, qd = ref.step(q, qd, torch.tensor(taus[k : k + 1]), c.dt)
    np.testing.assert_allclose(X[-1], np.concatenate([q[0], qd[0]]), atol=1e-12)
    cost, g = adjoint_cost_gradient(X, Fx, Fu, 7.0, 1.0, np.zeros(4))
    e = 1e-6
    for k, i in ((0, 1), (5, 3), (11, 0)):
        up, dn = taus.copy(), taus.copy()
        up[k, i] += e
        dn[k, i] -= e
        fd = (
            adjoint_cost_gradient(*ro(x0, up), 7.0, 1.0, np.zeros(4))[0]
            - adjoint_cost_gradient(*ro(x0, dn), 7.0, 1.0, np.zeros(4))[0]
        ) / (2 * e)
        assert g[k, i] == pytest.approx(fd, rel=1e-5, abs=1e-8)


def test_lqr_and_open_loop_replay_on_the_arm():
    """The LQR of the linearised gravity-compensated arm regulates the nominal arm, and its torques
    replayed open loop through the env give its episode reward (the bound's replay)."""
    mb = load_script("model_based_baselines")
    cfg = compose(SHORT + ["env.max_steps=60"])
    nominal = mb.Nominal(cfg)
    lqr = nominal.lqr(0.1)
    m = mb.score(lqr, cfg, "selection", 3)
    assert m["final_q"] < 1e-2 and m["diverged_frac"] == 0
    taus = mb.rollout_torques(lqr, cfg, "selection", 3)
    replay = mb.score(nominal.open_loop(taus), cfg, "selection", 3)
    assert replay["eval_reward"] == pytest.approx(m["eval_reward"], rel=1e-6)


def test_noisy_encoders_perturb_only_what_the_policy_sees():
    from tensordict import TensorDict
    from tensordict.nn import TensorDictModule
    from torch import nn

    mb = load_script("model_based_baselines")
    seen = {}

    class Record(nn.Module):
        def forward(self, q, obs):
            seen["q"], seen["obs"] = q, obs
            return -q

    policy = TensorDictModule(Record(), in_keys=["q", "observation"], out_keys=["action"])
    td = TensorDict({"q": torch.zeros(2000, 4), "observation": torch.zeros(2000, 8)}, [2000])
    out = mb.NoisyEncoders(policy, 1e-3, obs_q_scale=2.0)(td)
    assert torch.equal(td["q"], torch.zeros(2000, 4))  # the env's state is untouched
    assert seen["q"].std().item() == pytest.approx(1e-3, rel=0.05)
    assert torch.equal(seen["obs"][:, :4], seen["q"] / 2.0) and torch.equal(seen["obs"][:, 4:], torch.zeros(2000, 4))
    assert torch.equal(out["action"], -seen["q"])


# ----------------------------------------------------------------------------- variants
PAYLOAD = ["+experiment=model_based_payload", "env.max_steps=20"]


def test_the_bound_models_the_loaded_plant_and_the_controllers_the_nominal_arm():
    """A payload the controllers do not know: the peers' model stays nominal, the bound's step is the
    simulated (loaded) arm's, checked against the env's own rollout under the same torques."""
    mb = load_script("model_based_baselines")
    cfg = compose(PAYLOAD)
    nominal = mb.Nominal(cfg)
    assert not nominal.plant_is_nominal
    assert nominal.rollout.params.masses == (0.5, 0.5)
    assert nominal.plant_rollout.params.masses == pytest.approx((0.5, 0.8))
    env = TASKS["snake_arm"].make_env(cfg.env, 1, seed=7)
    td = env.reset()
    x0 = torch.cat([td["q"][0], td["qd"][0]]).double().numpy()
    taus = np.random.default_rng(0).uniform(-2.0, 2.0, (20, 4))
    qs = []
    for tau in taus:
        td["action"] = torch.as_tensor(tau, dtype=td["q"].dtype)[None]
        td = env.step(td)["next"]
        qs.append(td["q"][0].double().numpy())
    X_plant = nominal.plant_rollout(x0, taus)[0]
    X_nominal = nominal.rollout(x0, taus)[0]
    wrap = lambda a: np.angle(np.exp(1j * a))  # noqa: E731
    assert np.abs(wrap(X_plant[1:, :4] - np.array(qs))).max() < 1e-4
    assert np.abs(wrap(X_nominal[1:, :4] - np.array(qs))).max() > 1e-2  # the check can tell them apart


def test_the_bound_refuses_a_plant_drawn_per_episode():
    mb = load_script("model_based_baselines")
    env = TASKS["snake_arm"].make_env(compose(["+experiment=model_based_robust"]).env, 1, seed=0).config
    with pytest.raises(ValueError, match="env.mass_scale_range must have low == high"):
        mb.plant_params(env)


def test_a_randomised_run_is_scored_on_the_tasks_plant_with_its_own_observation():
    mb = load_script("model_based_baselines")
    run_cfg = compose(["+experiment=model_based_robust", "env.obs_q_scale=2.0"])
    c = mb.on_task(run_cfg, compose(["+experiment=model_based"]))
    assert list(c.env.mass_scale_range) == [1.0, 1.0] and c.env.disturbance == "none"
    assert c.env.obs_q_scale == 2.0 and c.run_name == "model_based_robust"
    assert mb.learner_name(c) == "learner (model_based_robust)"


def test_the_informed_peer_knows_the_payload_and_simulates_the_same_arm():
    mb = load_script("model_based_baselines")
    cfg = compose(PAYLOAD)
    known = mb.known_plant(cfg)
    informed = mb.Nominal(known)
    assert informed.plant_is_nominal and informed.rollout.params.masses == pytest.approx((0.5, 0.8))
    outs = []
    for c in (cfg, known):  # the same simulated arm either way
        env = TASKS["snake_arm"].make_env(c.env, 2, seed=7)
        td = env.reset()
        for _ in range(10):
            td["action"] = torch.full((2, 4), 1.0, dtype=td["q"].dtype)
            td = env.step(td)["next"]
        outs.append(td["q"])
    assert torch.allclose(outs[0], outs[1], atol=1e-5)
