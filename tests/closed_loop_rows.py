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


def run_rows(
    backend: str,
    duration: float,
    progress: bool = False,
    sample_dt: float = SAMPLE_DT,
    algorithm: str = "cholesky",
    only: tuple = (),
):
    """(closed_loop result, row labels ``"<condition> / <trajectory>"``).

    ``algorithm``: the torch path's forward dynamics of the robot: ``"cholesky"`` (its default with
    a robot per row) or ``"aba"`` (the articulated-body algorithm: the same physics with other
    round-off; it takes one robot per call, so each condition runs as its own closed loop).
    ``only``: condition names to run (default all)."""
    dyn = SnakeDynamics(ARM)
    trajs, names, _ = make_trajectory_set(1, ARM.reach, DURATION, 0, TrajectorySetConfig.from_dict(None))
    conds = [c for c in conditions() if not only or c[0] in only]
    groups = [conds] if algorithm == "cholesky" else [[c] for c in conds]
    parts, labels = [], []
    for group in groups:
        configs = [c for _, c in group for _ in trajs]
        labels += [f"{name} / {t}" for name, _ in group for t in names]
        plant = Plant(
            configs if len(configs) > len(trajs) else configs[0],
            ARM,
            [0] * len(configs) if len(configs) > len(trajs) else 0,
        )
        plant.dyn.algorithm = algorithm
        parts.append(
            closed_loop(
                dyn,
                PID(ARM.n_dof, model=dyn),
                [t for _ in group for t in trajs],
                duration,
                control_dt=0.01,
                sample_dt=sample_dt,
                plant=plant,
                generator=torch.Generator().manual_seed(3),
                backend=backend,
                progress=progress,
            )
        )
    return (parts[0] if len(parts) == 1 else torch.cat(parts, 0)), labels
