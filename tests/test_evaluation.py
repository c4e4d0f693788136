"""Error statistics and the data-set evaluation, checked against hand-computed values."""

import math

import pytest
import torch
from tensordict.nn import TensorDictModule

from snake_rl.evaluation.dataset import apply_actor, evaluate_dataset, plot_dataset_eval
from snake_rl.evaluation.metrics import error_stats, tip_errors
from tests.test_dataset_env import coded_database


def test_error_stats_by_hand():
    s = error_stats(torch.tensor([1.0, 2.0, 3.0, 6.0]))
    assert s["mean_error"] == pytest.approx(3.0)
    assert s["error_var"] == pytest.approx((4 + 1 + 0 + 9) / 4)  # the paper's "MSE": variance
    assert s["mse"] == pytest.approx((1 + 4 + 9 + 36) / 4)
    assert s["rmse"] == pytest.approx(math.sqrt(50 / 4))
    assert s["max_error"] == 6.0 and s["n_samples"] == 4


def test_paper_mse_is_below_squared_average():
    # The paper's PID figures (average 0.0119, MSE 2.543e-5) are only consistent with MSE = variance:
    # a variance can be below mean^2, the true mean square never is.
    e = 0.0119 + math.sqrt(2.543e-5) * torch.tensor([1.0, -1.0]).repeat(50)
    s = error_stats(e)
    assert s["mean_error"] == pytest.approx(0.0119)
    assert s["error_var"] == pytest.approx(2.543e-5, rel=1e-6)
    assert s["mse"] > s["mean_error"] ** 2 > s["error_var"]


def test_tip_errors_and_bad_input():
    assert torch.allclose(tip_errors(torch.tensor([[3.0, 4.0, 0.0]]), torch.zeros(1, 3)), torch.tensor([5.0]))
    with pytest.raises(ValueError, match="shape"):
        tip_errors(torch.zeros(2, 3), torch.zeros(3, 3))
    with pytest.raises(ValueError, match="empty"):
        error_stats(torch.zeros(0))
    with pytest.raises(ValueError, match="non-finite"):
        error_stats(torch.tensor([1.0, float("nan")]))


def test_evaluate_dataset_perfect_and_offset_correctors(tmp_path):
    db = coded_database(n=3, t=12)  # x_des = x_meas + (0, 0, 1)
    perfect = evaluate_dataset(lambda obs: obs + torch.tensor([0.0, 0.0, 1.0]), db, rows=[0, 2])
    m = perfect.metrics()
    assert m["mean_error"] == pytest.approx(0.0, abs=1e-6) and m["n_samples"] == 2 * 12
    assert m["pid_mean_error"] == pytest.approx(1.0) and m["pid_error_var"] == pytest.approx(0.0, abs=1e-9)
    module = TensorDictModule(torch.nn.Identity(), in_keys=["observation"], out_keys=["action"])
    uncorrected = evaluate_dataset(module, db).metrics(prefix="eval/")
    assert uncorrected["eval/mean_error"] == pytest.approx(1.0)
    png = plot_dataset_eval(perfect, tmp_path / "fig12.png", row=1, title="test")
    assert png.stat().st_size > 1000


def test_apply_actor_clips_to_box():
    low, high = torch.zeros(3), torch.ones(3)
    a = apply_actor(lambda o: o * 10, torch.tensor([[0.5, -0.5, 0.01]]), low, high)
    assert torch.allclose(a, torch.tensor([[1.0, 0.0, 0.1]]))
    with pytest.raises(ValueError, match="shape"):
        apply_actor(lambda o: o[..., :2], torch.zeros(4, 3))


def test_the_error_statistics_live_below_data_and_evaluation():
    # one implementation, below both layers: the database report and the evaluators use the same functions
    from snake_rl import evaluation
    from snake_rl.data import database_report
    from snake_rl.evaluation import metrics
    from snake_rl.trajectories import tracking_errors

    for name in ("error_stats", "tip_errors", "STAT_KEYS"):
        assert getattr(metrics, name) is getattr(evaluation, name) is getattr(tracking_errors, name)
    assert database_report.error_stats is tracking_errors.error_stats
    assert database_report.tip_errors is tracking_errors.tip_errors
