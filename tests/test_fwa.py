"""The (E)FWA minimiser on benchmark functions, and the FWA tuning of the BPNN-PID (tiny budget)."""

import json

import pytest
import torch

from snake_rl.controllers.fwa import fwa_minimize, rastrigin, sphere
from snake_rl.controllers.tuning import TunedBPNN, fwa_bpnn_pid, itae, tune_bpnn_pid
from snake_rl.dynamics import SnakeDynamics, SnakeParams

D = 10


def test_efwa_finds_shifted_sphere_minimum():
    res = fwa_minimize(lambda x: sphere(x, 1.7), [-100.0] * D, [100.0] * D, max_evals=20_000, seed=0)
    assert res.f < 1e-3
    assert float((res.x - 1.7).abs().max()) < 0.03
    assert res.n_evals == 20_000
    assert all(b <= a for a, b in zip(res.history, res.history[1:]))  # elitist: never gets worse


def test_fwa_finds_rastrigin_minimum_at_origin():
    res = fwa_minimize(rastrigin, [-5.12] * D, [5.12] * D, max_evals=20_000, seed=0, variant="fwa")
    assert res.f < 1e-6
    assert float(res.x.abs().max()) < 1e-4


@pytest.mark.parametrize("seed", [0, 1])
def test_efwa_on_shifted_rastrigin_beats_random_search(seed):
    f = lambda x: rastrigin(x, 1.3)  # noqa: E731
    res = fwa_minimize(f, [-5.12] * D, [5.12] * D, max_evals=20_000, seed=seed)
    g = torch.Generator().manual_seed(seed)
    random_best = float(f(torch.rand(20_000, D, generator=g, dtype=torch.float64) * 10.24 - 5.12).min())
    assert res.f < 15.0
    assert res.f < random_best / 4


@pytest.mark.parametrize("variant", ["fwa", "efwa", "dynfwa"])
def test_batches_budget_bounds_and_seed(variant):
    lo, hi = torch.tensor([-1.0, 0.0, 2.0]), torch.tensor([1.0, 5.0, 2.5])
    calls = []

    def f(x):
        calls.append(x.clone())
        return sphere(x, 0.3)

    res = fwa_minimize(f, lo, hi, max_evals=500, seed=3, variant=variant)
    pts = torch.cat(calls)
    assert pts.shape[0] == res.n_evals == 500
    assert bool((pts >= lo.double()).all() and (pts <= hi.double()).all())
    assert len(calls) > 5 and all(c.dim() == 2 and c.shape[1] == 3 for c in calls)
    assert res.f == pytest.approx(float(sphere(pts, 0.3).min()))
    again = fwa_minimize(lambda x: sphere(x, 0.3), lo, hi, max_evals=500, seed=3, variant=variant)
    torch.testing.assert_close(again.x, res.x)


def test_initial_point_is_kept_and_nan_is_worst():
    x0 = torch.full((D,), 0.5, dtype=torch.float64)
    res = fwa_minimize(lambda x: sphere(x, 0.5), [-5.0] * D, [5.0] * D, max_evals=30, seed=0, x0=x0)
    assert res.f == 0.0
    nan_f = lambda x: torch.where(x[:, 0] > 0, torch.full((x.shape[0],), float("nan"), dtype=x.dtype), sphere(x, -1.0))  # noqa: E731
    res = fwa_minimize(nan_f, [-2.0] * D, [2.0] * D, max_evals=2000, seed=0)
    assert res.x[0] <= 0 and res.f < 10.0


def test_bad_arguments():
    with pytest.raises(ValueError, match="upper > lower"):
        fwa_minimize(sphere, [1.0, 0.0], [0.0, 1.0])
    with pytest.raises(ValueError, match="0 < a < b < 1"):
        fwa_minimize(sphere, [0.0], [1.0], a=0.9, b=0.5)
    with pytest.raises(ValueError, match="variant"):
        fwa_minimize(sphere, [0.0], [1.0], variant="pso")
    with pytest.raises(ValueError, match="one fitness per candidate"):
        fwa_minimize(lambda x: x.sum(), [0.0], [1.0], max_evals=20)


def test_tuning_tiny_budget_improves_on_default_and_round_trips(tmp_path):
    dyn = SnakeDynamics(SnakeParams(n_links=2, link_length=0.3, link_mass=0.5))
    from snake_rl.trajectories import Circle

    traj = Circle(center=(0.0, 0.35, 0.0), radius=0.15, period=5.0)
    tuned = tune_bpnn_pid(dyn, trajectory=traj, duration=0.3, max_evals=10, n_fireworks=2, n_sparks=4, n_gaussian=1)
    assert tuned.fitness <= tuned.baseline_fitness
    assert 1e-3 <= tuned.lr <= 10**0.5 and 0.0 <= tuned.momentum <= 0.9
    # the reported fitness is reproduced by an independent rollout of the saved controller
    path = tuned.save(tmp_path / "tuned.json")
    ctrl, loaded = fwa_bpnn_pid(dyn, path=path)
    assert loaded.fitness == tuned.fitness
    from snake_rl.controllers import closed_loop

    td = closed_loop(dyn, ctrl, traj, 0.3, sample_dt=0.01)
    assert float(itae(td, 0.01)[0]) == pytest.approx(tuned.fitness, rel=1e-9)
    data = json.loads(path.read_text())
    data["format_version"] = 99
    (tmp_path / "bad.json").write_text(json.dumps(data))
    with pytest.raises(ValueError, match="format_version"):
        TunedBPNN.load(tmp_path / "bad.json")


def test_fwa_bpnn_pid_without_path_uses_the_shipped_parameters():
    from snake_rl.controllers.bpnn_pid import BPNNConfig
    from snake_rl.controllers.tuned_default import TUNED

    dyn = SnakeDynamics(SnakeParams(n_links=2, link_length=0.3, link_mass=0.5))
    ctrl, tuned = fwa_bpnn_pid(dyn)  # no path, no tuning keywords: nothing is simulated
    assert tuned.fitness == TUNED["fitness"] and tuned.fitness < tuned.baseline_fitness
    assert ctrl.config == BPNNConfig(**TUNED["config"])
    torch.testing.assert_close(ctrl.w1_init, torch.tensor(TUNED["w1"], dtype=torch.float64))
    assert float(ctrl.lr) == TUNED["lr"]
