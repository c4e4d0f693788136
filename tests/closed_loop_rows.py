"""The closed loops the compiled backend is checked on (``tests/test_compiled_loop.py``,
``scripts/closed_loop_reference.py``): realistic robot 0, the joint PID, two trajectories, one row
per plant condition."""

from __future__ import annotations

import torch

from snake_rl.controllers import PID, closed_loop
from snake_rl.controllers.plant import EFFECTS, Plant, PlantConfig, only, without
from snake_rl.dynamics import SnakeDynamics, SnakeParams
from snake_rl.kinematics import solve_ik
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
    q0_jitter: tuple = (0.0, 0),
):
    """(closed_loop result, row labels ``"<condition> / <trajectory>"``).

    ``algorithm``: the torch path's forward dynamics of the robot: ``"cholesky"`` (its default with
    a robot per row) or ``"aba"`` (the articulated-body algorithm: the same physics with other
    round-off; it takes one robot per call, so each condition runs as its own closed loop).
    ``only``: condition names to run (default all). ``q0_jitter = (size, seed)``: the start posture
    (the nominal IK of each first point) moved by uniform noise of ``size`` rad."""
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
        rows_tr = [t for _ in group for t in trajs]
        q0 = None
        if q0_jitter[0]:
            x0 = torch.stack([t.positions(torch.zeros(1, dtype=torch.float64))[0] for t in rows_tr])
            g = torch.Generator().manual_seed(int(q0_jitter[1]))
            q0 = solve_ik(dyn, x0).q + q0_jitter[0] * (2 * torch.rand(len(rows_tr), ARM.n_dof, generator=g) - 1)
        parts.append(
            closed_loop(
                dyn,
                PID(ARM.n_dof, model=dyn),
                rows_tr,
                duration,
                control_dt=0.01,
                sample_dt=sample_dt,
                plant=plant,
                generator=torch.Generator().manual_seed(3),
                backend=backend,
                progress=progress,
                q0=q0,
            )
        )
    return (parts[0] if len(parts) == 1 else torch.cat(parts, 0)), labels
