"""Data-set evaluation of a learned position corrector (the paper's Table 2 / Figure 12).

The greedy actor maps every measured tip ``x_meas`` of the chosen trajectories to a corrected
position ``a``; its error is ``|a - x_des|``. Beside it, the PID's own error ``|x_meas - x_des|``
on the same samples (the paper's FWA-BPNN-PID column).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional, Sequence, Union

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from snake_rl import atomic
from snake_rl.envs.dataset_tracking import CorrectorSpec, desired_velocity
from snake_rl.evaluation.metrics import error_stats, tip_errors

Actor = Union[TensorDictModuleBase, Callable[[torch.Tensor], torch.Tensor]]


def apply_actor(
    actor: Actor,
    observation: torch.Tensor,
    low: Optional[torch.Tensor] = None,
    high: Optional[torch.Tensor] = None,
    observation_key: str = "observation",
    action_key: str = "action",
    action_dim: Optional[int] = None,
) -> torch.Tensor:
    """The deterministic (greedy) action for ``observation`` (``(..., 3)``), clipped to ``[low, high]``.

    ``actor`` is a TensorDict module reading ``observation_key`` and writing ``action_key``, or a
    plain tensor-to-tensor callable. Exploration is off and no graph is recorded. The action has
    the observation's shape unless ``action_dim`` gives its last size.
    """
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        if isinstance(actor, TensorDictModuleBase):
            td = TensorDict({observation_key: observation}, batch_size=observation.shape[:-1])
            action = actor(td).get(action_key)
        else:
            action = actor(observation)
    expected = observation.shape if action_dim is None else observation.shape[:-1] + (action_dim,)
    if action.shape != expected:
        raise ValueError(f"actor returned shape {tuple(action.shape)}, expected {tuple(expected)}")
    if low is not None and high is not None:
        action = torch.maximum(torch.minimum(action, high.to(action)), low.to(action))
    return action


@dataclass
class DatasetEval:
    """Per-sample results of :func:`evaluate_dataset` on ``(n_rows, T)`` samples."""

    rows: list[int]
    t: torch.Tensor  # (n_rows, T) sample times
    x_des: torch.Tensor  # (n_rows, T, 3)
    x_meas: torch.Tensor  # (n_rows, T, 3)
    action: torch.Tensor  # (n_rows, T, 3) the corrected positions
    error: torch.Tensor  # (n_rows, T) |action - x_des|
    pid_error: torch.Tensor  # (n_rows, T) |x_meas - x_des|

    def metrics(self, prefix: str = "") -> dict[str, float]:
        """The actor's statistics (``mean_error``, ``error_var``, ``mse``, ...) and the PID's (``pid_*``)."""
        out = {f"{prefix}{k}": v for k, v in error_stats(self.error).items()}
        out.update({f"{prefix}pid_{k}": v for k, v in error_stats(self.pid_error).items() if k != "n_samples"})
        return out


def evaluate_dataset(
    actor: Actor,
    database: TensorDictBase,
    rows: Optional[Sequence[int]] = None,
    low: Optional[torch.Tensor] = None,
    high: Optional[torch.Tensor] = None,
    corrector: CorrectorSpec = CorrectorSpec(),
    sample_dt: float = 1.0,
) -> DatasetEval:
    """Apply the greedy ``actor`` to every sample of ``database[rows]`` (all rows if ``None``).

    ``low``/``high``: the env's action box (the env clips actions the same way). ``corrector``: the
    input / action layout the actor was trained with (the env's), ``sample_dt`` the sample time
    of the desired velocity's finite difference. ``action`` is the corrected position.
    """
    if database.batch_dims != 2:
        raise ValueError("database must have batch dims (n_trajectories, T)")
    n = database.batch_size[0]
    rows = list(range(n)) if rows is None else [int(r) for r in rows]
    if not rows or any(not 0 <= r < n for r in rows):
        raise ValueError(f"rows must be a non-empty list in [0, {n - 1}], got {rows}")
    sub = database[torch.tensor(rows)]
    x_des, x_meas = sub.get("x_des"), sub.get("x_meas")
    params = next(iter(actor.parameters()), None) if hasattr(actor, "parameters") else None
    dtype = params.dtype if params is not None else x_meas.dtype
    obs = corrector.observation(x_meas, desired_velocity(x_des, sample_dt)).to(dtype)
    action = apply_actor(actor, obs, low, high, action_dim=3).to(x_des.dtype)
    action = corrector.position(x_meas, action)
    t = sub.get("t") if "t" in sub.keys() else torch.arange(sub.batch_size[1]).expand(len(rows), -1)
    if t.dim() == 3:
        t = t.squeeze(-1)
    return DatasetEval(
        rows=rows,
        t=t,
        x_des=x_des,
        x_meas=x_meas,
        action=action,
        error=tip_errors(action, x_des),
        pid_error=tip_errors(x_meas, x_des),
    )


def plot_dataset_eval(result: DatasetEval, path: Union[str, Path], row: int = 0, title: str = "") -> Path:
    """Figure 12 of the paper for one trajectory: error curve (left), output positions (right).

    ``row`` indexes ``result.rows``. Returns the PNG path.
    """
    from matplotlib.figure import Figure  # at first use: the evaluator's tables need no matplotlib

    if not 0 <= row < len(result.rows):
        raise ValueError(f"row must be in [0, {len(result.rows) - 1}], got {row}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    t = result.t[row].cpu().numpy()
    fig = Figure(figsize=(11, 3.8))
    ax_e, ax_o = fig.subplots(1, 2)
    ax_e.plot(t, result.error[row].cpu().numpy(), label="DDPG corrector |a - x_des|")
    ax_e.plot(t, result.pid_error[row].cpu().numpy(), label="PID |x_meas - x_des|", alpha=0.7)
    ax_e.set_xlabel("t (s)")
    ax_e.set_ylabel("error (m)")
    ax_e.legend(fontsize=8)
    ax_e.set_title("error curve")
    for k, name in enumerate("xyz"):
        line = ax_o.plot(t, result.action[row, :, k].cpu().numpy(), label=f"{name} output")[0]
        ax_o.plot(
            t, result.x_des[row, :, k].cpu().numpy(), "--", color=line.get_color(), alpha=0.6, label=f"{name} desired"
        )
    ax_o.set_xlabel("t (s)")
    ax_o.set_ylabel("position (m)")
    ax_o.legend(fontsize=7, ncol=2)
    ax_o.set_title("output value")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return atomic.save_figure(fig, path, dpi=100)
