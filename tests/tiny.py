"""Overrides of a tiny, gentle model-based run shared by the training, checkpoint, export and wandb
tests: short episodes, weak torques, starts near the target, small networks."""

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
