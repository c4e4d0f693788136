"""Overrides of a tiny, gentle model-based run shared by the training, checkpoint, export and wandb
tests: short episodes, weak torques, starts near the target, small networks; and a tiny data-driven run."""

from snake_rl.data.build import build_database, default_config

TINY_ARM = [
    "env.max_steps=8",
    "env.tau_max=0.5",
    "env.init_q_range=[-0.2,0.2]",
    "train.num_envs=2",
    "train.updates_per_batch=3",
    "train.warmup_frames=8",
    "agent.batch_size=8",
    "buffer.capacity=512",
    "train.eval_envs=2",
    "train.progress=false",
    "network.critic_obs_layers=[16,24]",
    "network.critic_action_layer=24",
    "network.actor_layers=[16,24]",
]
#: A three-episode model_based run with one evaluation before training, no figures.
TINY_MODEL_BASED = ["+experiment=model_based", *TINY_ARM, "train.plots=false", "train.episodes=3", "train.eval_at=[0]"]
#: A two-episode data_driven run on a tiny database (add ``env.database=...``), no figures.
TINY_DATA_DRIVEN = [
    "+experiment=data_driven",
    "env.samples_per_episode=3",
    "env.heldout_trajectories=[-1]",
    "train.episodes=2",
    "train.num_envs=2",
    "train.updates_per_batch=2",
    "train.warmup_frames=4",
    "agent.batch_size=4",
    "train.checkpoint_every=0",
    "train.progress=false",
    "train.plots=false",
]

#: Overrides of a small database build (``python -m snake_rl.data.build``): a 3-link ideal arm under the PID.
TINY_BUILD = [
    "arm.n_links=3",
    "arm.link_length=0.35",
    "control_dt=0.02",
    "progress=false",
    "controller=pid",
    "plant=ideal",
]


def tiny_pid_database(out, n_trajectories: int):
    """A database built by the real builder in seconds: a 3-link ideal arm under the PID, 4 s paths."""
    cfg = default_config(["plant=ideal", "failures.max_tip_error=0.1"])
    cfg.update(
        {
            "out": str(out),
            "n_trajectories": n_trajectories,
            "duration": 4.0,
            "samples_per_episode": 3,
            "control_dt": 0.02,
            "controller": "pid",
            "progress": False,
        }
    )
    cfg["arm"] = {**cfg["arm"], "n_links": 3, "link_length": 0.35}
    return build_database(cfg)
