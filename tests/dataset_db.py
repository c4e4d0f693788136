"""A small synthetic database in the data helper's on-disk format, written without simulating.

Row i is a circle of radius 0.2 + 0.02 i in the plane y = 0.65; the "controller" lags: x_meas is
x_des delayed by ``lag`` samples plus a small offset, so the correction x_meas -> x_des is learnable.
"""

import math

import torch
from tensordict import TensorDict

from snake_rl.data import schema, write_database


def synthetic_samples(n_traj: int = 4, n_samples: int = 21, n_dof: int = 4, lag: int = 1, seed: int = 0) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    t = torch.arange(n_samples, dtype=torch.float32).expand(n_traj, -1).clone()
    r = 0.2 + 0.02 * torch.arange(n_traj, dtype=torch.float32)[:, None]
    phi = 2 * math.pi * t / (n_samples - 1)
    x_des = torch.stack([r * torch.cos(phi), 0.65 + 0 * phi, -r * torch.sin(phi)], -1)
    x_tip = torch.cat([x_des[:, :1].expand(-1, lag, -1), x_des[:, : n_samples - lag]], 1) + 0.002
    x_meas = x_tip + 0.0005 * torch.randn(x_tip.shape, generator=g)
    vec = {"3": 3, "dof": n_dof}
    data = {"t": t, "x_des": x_des, "x_meas": x_meas, "x_set": x_des.clone(), "x_tip": x_tip}
    for key, kind in schema.SAMPLE_VECTORS.items():
        if key not in data:
            data[key] = 0.01 * torch.randn(n_traj, n_samples, vec[kind], generator=g)
    return TensorDict(data, batch_size=[n_traj, n_samples])


def write_synthetic_database(path, n_traj: int = 4, n_samples: int = 21, samples_per_episode: int = 10, **kw):
    samples = synthetic_samples(n_traj, n_samples, **kw)
    names = ["paper_circle"] + [f"circle_{i}" for i in range(1, n_traj)]
    return write_database(
        samples,
        path,
        samples_per_episode=samples_per_episode,
        sample_dt=1.0,
        trajectory_names=names,
        config={"synthetic": True},
        seed=0,
    )
