"""The closed loops the compiled backend is checked on (``tests/test_compiled_loop.py``,
``scripts/closed_loop_reference.py``): realistic robot 0, the joint PID, two trajectories, one row
per plant condition."""

from __future__ import annotations

import torch

from snake_rl.controllers import PID, closed_loop
from snake_rl.controllers.plant import EFFECTS, Plant, PlantConfig, only, without
from snake_rl.dynamics import SnakeDynamics, SnakeParams
from snake_rl.trajectories.sets import TrajectorySetConfig, make_trajectory_set

ARM = SnakeParams(n_links=10, link_length=0.1, link_mass=0.1)
DURATION = 100.0
SAMPLE_DT = 1.0
KEYS = ("x_tip", "q", "q_link")
#: every effect but the encoder quantisation (module docstring of tests/test_compiled_loop.py)
SMOOTH = "all but quantisation"


def conditions() -> list[tuple[str, PlantConfig]]:
    real = PlantConfig()
    return [(SMOOTH, without(real, "quantisation"))] + [(e, only(real, e)) for e in EFFECTS] + [("all", real)]


def run_rows(backend: str, duration: float, progress: bool = False, sample_dt: float = SAMPLE_DT):
    """(closed_loop result, row labels ``"<condition> / <trajectory>"``)."""
    dyn = SnakeDynamics(ARM)
    trajs, names, _ = make_trajectory_set(1, ARM.reach, DURATION, 0, TrajectorySetConfig.from_dict(None))
    conds = conditions()
    configs = [c for _, c in conds for _ in trajs]
    labels = [f"{name} / {t}" for name, _ in conds for t in names]
    plant = Plant(configs, ARM, [0] * len(configs))
    td = closed_loop(
        dyn,
        PID(ARM.n_dof, model=dyn),
        [t for _ in conds for t in trajs],
        duration,
        control_dt=0.01,
        sample_dt=sample_dt,
        plant=plant,
        generator=torch.Generator().manual_seed(3),
        backend=backend,
        progress=progress,
    )
    return td, labels
