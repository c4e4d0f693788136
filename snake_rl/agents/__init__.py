"""Agents: the paper's networks, DDPG/TD3/TD3+BC from TorchRL losses, exploration."""

from snake_rl.agents.agent import Agent, make_loss
from snake_rl.agents.exploration import make_exploration
from snake_rl.agents.networks import PaperCritic, linear_widths, make_actor, make_critic, mlp

__all__ = ["Agent", "PaperCritic", "linear_widths", "make_actor", "make_critic", "make_exploration", "make_loss", "mlp"]
