"""FWA-BPNN-PID: the Fireworks Algorithm tunes the BPNN-PID's initial weights and learning rate.

The search vector is theta = [W1 (H x 4, row-major), W2 (3 x H), log10(lr), momentum] (D = 7 H + 2)
in the box ``weight_bound`` (|W| <= 1 by default), ``log10_lr`` in [-3, 0.5], momentum in [0, 0.9].
Each candidate's fitness is the ITAE of the tip error over a short closed-loop rollout,

    ITAE = sum_k t_k |x_tip(t_k) - x_des(t_k)| dt        (t_k = k dt, every control step),

with all candidates simulated as one batch (one batch row per candidate). The BPNN-PID's default
initial point (seeded weights, the config's lr and momentum) is the first firework, so the tuned
fitness is never worse than the untuned one on the tuning rollout.

:class:`TunedBPNN` holds the result; ``save(path)`` / ``TunedBPNN.load(path)`` round-trip it as
JSON; :func:`default_fwa_bpnn_pid` uses the parameters shipped in
:mod:`snake_rl.controllers.tuned_default`, and :func:`fwa_bpnn_pid` loads a saved file, tunes (and
saves) when asked, or falls back to the shipped parameters, so a database build need not re-tune.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Union

import torch

from snake_rl.controllers.base import DEFAULT_DT, DEFAULT_TAU_MAX
from snake_rl.controllers.bpnn_pid import BPNNPID, N_GAINS, N_INPUTS, BPNNConfig
from snake_rl.controllers.fwa import fwa_minimize
from snake_rl.controllers.simulate import closed_loop
from snake_rl.controllers.tuned_default import TUNED
from snake_rl.trajectories import Circle, Trajectory

#: Search box of the tuned parameters.
WEIGHT_BOUND = 1.0
LOG10_LR_RANGE = (-3.0, 0.5)
MOMENTUM_RANGE = (0.0, 0.9)
#: Default tuning budget: small, so that tuning takes tens of seconds on a CPU.
DEFAULT_TUNE_DURATION = 2.0
DEFAULT_MAX_EVALS = 60
FORMAT_VERSION = 1


@dataclass
class TunedBPNN:
    """Tuned initial weights and learning parameters of a BPNN-PID, with how they were obtained."""

    w1: list  # (H, 4) nested lists
    w2: list  # (3, H)
    lr: float
    momentum: float
    config: dict  # BPNNConfig fields
    fitness: float  # ITAE of the tuned parameters on the tuning rollout
    baseline_fitness: float  # ITAE of the untuned default
    n_evals: int
    history: list = field(default_factory=list)
    meta: dict = field(default_factory=dict)

    def controller(self, n_dof: int, model=None, dt: float = DEFAULT_DT, tau_max=DEFAULT_TAU_MAX, **kw) -> BPNNPID:
        """A fresh :class:`BPNNPID` starting from these parameters."""
        cfg = BPNNConfig(**self.config)
        return BPNNPID(
            n_dof,
            cfg,
            dt=dt,
            tau_max=tau_max,
            model=model,
            w1=torch.tensor(self.w1, dtype=torch.float64),
            w2=torch.tensor(self.w2, dtype=torch.float64),
            lr=self.lr,
            momentum=self.momentum,
            **kw,
        )

    def save(self, path: Union[str, Path]) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        data = self.to_dict()
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(json.dumps(data, indent=1))
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path: Union[str, Path]) -> TunedBPNN:
        return cls.from_dict(json.loads(Path(path).read_text()), source=str(path))

    @classmethod
    def from_dict(cls, data: dict, source: str = "tuned parameters") -> TunedBPNN:
        data = dict(data)
        path = source
        version = data.pop("format_version", None)
        if version != FORMAT_VERSION:
            raise ValueError(f"{path}: format_version must be {FORMAT_VERSION}, got {version!r}")
        names = {f.name for f in dataclasses.fields(cls)}
        missing = names - set(data) - {"history", "meta"}
        if missing:
            raise ValueError(f"{path}: missing fields {sorted(missing)}")
        tuned = cls(**{k: v for k, v in data.items() if k in names})
        cfg = BPNNConfig(**tuned.config)  # validates
        h = cfg.hidden
        if torch.tensor(tuned.w1).shape != (h, N_INPUTS) or torch.tensor(tuned.w2).shape != (N_GAINS, h):
            raise ValueError(f"{path}: w1 must be {h}x{N_INPUTS} and w2 {N_GAINS}x{h} for hidden={h}")
        return tuned

    def to_dict(self) -> dict:
        return {**dataclasses.asdict(self), "format_version": FORMAT_VERSION}


def search_box(config: BPNNConfig, weight_bound: float = WEIGHT_BOUND) -> tuple[torch.Tensor, torch.Tensor]:
    """(lower, upper) of theta (module docstring)."""
    nw = config.n_weights
    lo = torch.cat([torch.full((nw,), -weight_bound), torch.tensor([LOG10_LR_RANGE[0], MOMENTUM_RANGE[0]])])
    hi = torch.cat([torch.full((nw,), weight_bound), torch.tensor([LOG10_LR_RANGE[1], MOMENTUM_RANGE[1]])])
    return lo.double(), hi.double()


def unpack(theta: torch.Tensor, config: BPNNConfig):
    """theta (P, D) -> w1 (P, H, 4), w2 (P, 3, H), lr (P,), momentum (P,)."""
    h = config.hidden
    n1 = h * N_INPUTS
    w1 = theta[:, :n1].reshape(-1, h, N_INPUTS)
    w2 = theta[:, n1 : n1 + N_GAINS * h].reshape(-1, N_GAINS, h)
    return w1, w2, 10.0 ** theta[:, -2], theta[:, -1]


def pack(w1: torch.Tensor, w2: torch.Tensor, lr: float, momentum: float) -> torch.Tensor:
    """Inverse of :func:`unpack` for one parameter set, (D,)."""
    return torch.cat([w1.reshape(-1), w2.reshape(-1), torch.tensor([math.log10(lr), momentum], dtype=w1.dtype)])


def itae(td, dt: float) -> torch.Tensor:
    """ITAE of the tip error of a :func:`closed_loop` result recorded every control step, (B,)."""
    err = (td["x_tip"] - td["x_des"]).norm(dim=-1)
    return (td["t"] * err).sum(-1) * dt


def tune_bpnn_pid(
    dyn,
    model=None,
    trajectory: Optional[Trajectory] = None,
    duration: float = DEFAULT_TUNE_DURATION,
    control_dt: float = DEFAULT_DT,
    tau_max=DEFAULT_TAU_MAX,
    config: Optional[BPNNConfig] = None,
    max_evals: int = DEFAULT_MAX_EVALS,
    n_fireworks: int = 4,
    n_sparks: int = 16,
    n_gaussian: int = 2,
    variant: str = "efwa",
    seed: int = 0,
    tau_dist=None,
    progress: bool = False,
) -> TunedBPNN:
    """Tune a BPNN-PID on ``dyn`` with the (E)FWA; returns a :class:`TunedBPNN`.

    Args:
        dyn: the plant ``SnakeDynamics``. model: the controller's model (default ``dyn``).
        trajectory: tuning trajectory (default the paper circle); duration: rollout seconds.
        control_dt, tau_max: of the controller. config: :class:`BPNNConfig` (default values).
        max_evals, n_fireworks, n_sparks, n_gaussian, variant, seed: of :func:`fwa_minimize`.
        tau_dist: optional plant torque disturbance during the rollouts.
        progress: print the best fitness after each generation.
    """
    config = config or BPNNConfig()
    model = dyn if model is None else model
    trajectory = trajectory or Circle()
    lower, upper = search_box(config)
    base = BPNNPID(dyn.n_dof, config, dt=control_dt, tau_max=tau_max, model=model, seed=seed)
    x0 = pack(base.w1_init, base.w2_init, config.lr, config.momentum).clamp(lower, upper)

    def rollout(theta: torch.Tensor) -> torch.Tensor:
        w1, w2, lr, mom = unpack(theta.to(dyn.dtype), config)
        ctrl = BPNNPID(
            dyn.n_dof, config, dt=control_dt, tau_max=tau_max, model=model, w1=w1, w2=w2, lr=lr, momentum=mom
        )
        td = closed_loop(
            dyn,
            ctrl,
            trajectory,
            duration,
            control_dt=control_dt,
            sample_dt=control_dt,
            batch_size=theta.shape[0],
            tau_dist=tau_dist,
        )
        return itae(td, control_dt)

    def fitness(theta: torch.Tensor) -> torch.Tensor:
        """Batched rollout; a batch that fails numerically is split until the failing candidates get +inf."""
        try:
            return rollout(theta)
        except (FloatingPointError, RuntimeError):  # torch.linalg errors are RuntimeErrors
            if theta.shape[0] == 1:
                return torch.full((1,), math.inf, dtype=torch.float64)
            half = theta.shape[0] // 2
            return torch.cat([fitness(theta[:half]), fitness(theta[half:])])

    baseline = float(fitness(x0.unsqueeze(0))[0])
    cb = (
        (lambda gen, r: print(f"FWA generation {gen}: best ITAE {r.f:.6g} after {r.n_evals} evaluations", flush=True))
        if progress
        else None
    )
    res = fwa_minimize(
        fitness,
        lower,
        upper,
        n_fireworks=n_fireworks,
        n_sparks=n_sparks,
        n_gaussian=n_gaussian,
        max_evals=max_evals,
        seed=seed,
        variant=variant,
        x0=x0,
        callback=cb,
    )
    w1, w2, lr, mom = unpack(res.x.unsqueeze(0), config)
    meta = {
        "duration": duration,
        "control_dt": control_dt,
        "trajectory": type(trajectory).__name__,
        "variant": variant,
        "seed": seed,
        "n_links": dyn.n_links,
        "kinematics": dyn.params.kinematics,
    }
    return TunedBPNN(
        w1[0].tolist(),
        w2[0].tolist(),
        float(lr[0]),
        float(mom[0]),
        dataclasses.asdict(config),
        float(res.f),
        baseline,
        res.n_evals + 1,
        res.history,
        meta,
    )


def fwa_bpnn_pid(
    dyn,
    model=None,
    path: Union[None, str, Path] = None,
    dt: float = DEFAULT_DT,
    tau_max=DEFAULT_TAU_MAX,
    retune: bool = False,
    **tune_kw,
) -> tuple[BPNNPID, TunedBPNN]:
    """The FWA-BPNN-PID controller and its parameters, tuning only when asked or needed.

    * ``path`` names an existing file and ``retune`` is false: load it;
    * ``retune``, or tuning keywords (``max_evals``, ``duration``, ... of :func:`tune_bpnn_pid`), or a
      ``path`` that does not exist yet: tune (and save to ``path`` if given);
    * otherwise: the parameters shipped with the package (:func:`default_fwa_bpnn_pid`).

    ``model`` defaults to ``dyn`` (the plant's own model for inertia weighting and gravity feed-forward).
    Returns (controller, tuned parameters).
    """
    model = dyn if model is None else model
    exists = path is not None and Path(path).exists()
    if exists and not retune:
        tuned = TunedBPNN.load(path)
    elif retune or tune_kw or path is not None:
        tuned = tune_bpnn_pid(dyn, model=model, control_dt=dt, tau_max=tau_max, **tune_kw)
        if path is not None:
            tuned.save(path)
    else:
        return default_fwa_bpnn_pid(dyn, model=model, dt=dt, tau_max=tau_max)
    return tuned.controller(dyn.n_dof, model=model, dt=dt, tau_max=tau_max), tuned


def default_fwa_bpnn_pid(dyn, model=None, dt: float = DEFAULT_DT, tau_max=DEFAULT_TAU_MAX) -> tuple[BPNNPID, TunedBPNN]:
    """The project's FWA-BPNN-PID from the parameters shipped in :mod:`snake_rl.controllers.tuned_default`.

    They were tuned on the 10 x 0.1 m x 0.1 kg arm and the paper circle (the module records the
    command); the network is per joint, so they apply to any arm, tuned or not.
    """
    tuned = TunedBPNN.from_dict(TUNED, source="snake_rl.controllers.tuned_default")
    model = dyn if model is None else model
    return tuned.controller(dyn.n_dof, model=model, dt=dt, tau_max=tau_max), tuned


__all__ = ["TunedBPNN", "tune_bpnn_pid", "fwa_bpnn_pid", "default_fwa_bpnn_pid", "itae", "search_box", "pack", "unpack"]
