"""A plain-torch DDPG update on the TorchRL loss module's own parameters (``agent.fast_update``).

:class:`FastDDPGUpdate` computes exactly what :class:`torchrl.objectives.DDPGLoss` (TD(0) value
estimator, ``l2`` or ``l1``/``smooth_l1`` loss, mean reduction) and :class:`torchrl.objectives.SoftUpdate`
compute, in the same order as :meth:`snake_rl.agents.Agent.update` calls them, but without the
per-call functional parameter swapping (``TensorDictParams.to_module``), ``TensorDict`` copies and
value-estimator dispatch that dominate the cost for the paper's small networks:

- critic step: ``y = r + gamma * (1 - terminated) * Q'(s', mu'(s'))`` under ``torch.no_grad()``
  with the target networks, loss ``mse(Q(s, a), y)``;
- actor step (every ``policy_delay``-th call): loss ``-mean Q(s, mu(s))`` with the critic's
  weights held fixed (gradients flow to the actor only, like TorchRL's detached value params);
- soft update: ``target.lerp_(online, 1 - eps)`` (SoftUpdate's formula, ``eps = 1 - tau``) as one
  ``torch._foreach_lerp_`` over all target tensors.

The online and target tensors ARE the loss module's (``loss.actor_network_params``,
``loss.target_value_network_params``, ...): the same optimisers step them, checkpoints and
``q_value`` see them, and the TorchRL path can be switched back at any time. The networks must be
the ones of :mod:`snake_rl.agents.networks` (Linear/ReLU MLP actor + TanhModule, :class:`PaperCritic`);
anything else raises ``ValueError`` at construction. ``tests/test_agents.py`` checks that N updates
give the same parameters as the TorchRL-loss path from the same seed and batches.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from snake_rl.agents.networks import PaperCritic

_LOSSES = {"l2": F.mse_loss, "l1": F.l1_loss, "smooth_l1": F.smooth_l1_loss}


def _linear_chain(seq: nn.Sequential, name: str) -> list[str]:
    """Parameter-name prefixes of the Linear layers of a Linear(-ReLU-Linear)* chain."""
    mods = list(seq)
    ok = len(mods) % 2 == 1 and all(isinstance(m, nn.Linear) for m in mods[0::2]) \
        and all(isinstance(m, nn.ReLU) for m in mods[1::2])
    if not ok:
        raise ValueError(f"agent.fast_update needs {name} to be Linear(-ReLU-Linear)*, got {seq}")
    return [str(i) for i in range(0, len(mods), 2)]


def _mlp(x: torch.Tensor, layers: list[tuple[torch.Tensor, torch.Tensor]]) -> torch.Tensor:
    for w, b in layers[:-1]:
        x = torch.relu(F.linear(x, w, b))
    w, b = layers[-1]
    return F.linear(x, w, b)


class _Nets:
    """Parameter tensors of one (actor, critic) pair, taken from TensorDictParams by name."""

    def __init__(self, actor_params, critic_params, actor_prefixes, critic_obs_prefixes):
        def get(td, name):
            return td.get(tuple(name.split(".")))

        def lin(td, prefix):
            return get(td, prefix + ".weight"), get(td, prefix + ".bias")

        self.actor = [lin(actor_params, f"module.0.module.{p}") for p in actor_prefixes]
        self.low = get(actor_params, "module.1.action_low")
        self.high = get(actor_params, "module.1.action_high")
        self.critic_obs = [lin(critic_params, f"module.obs_path.{p}") for p in critic_obs_prefixes]
        self.critic_action = lin(critic_params, "module.action_path")
        self.critic_head = lin(critic_params, "module.head.1")

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        t = _mlp(obs, self.actor).tanh()
        return self.low + (self.high - self.low) * (t + 1) / 2  # TanhModule's map

    def q(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        h = _mlp(obs, self.critic_obs) + F.linear(action, *self.critic_action)
        return F.linear(torch.relu(h), *self.critic_head)

    def actor_tensors(self) -> list[torch.Tensor]:
        return [t for wb in self.actor for t in wb]

    def critic_tensors(self) -> list[torch.Tensor]:
        return [t for wb in (*self.critic_obs, self.critic_action, self.critic_head) for t in wb]


class FastDDPGUpdate:
    """The DDPG update of ``agent`` (an :class:`snake_rl.agents.Agent` with ``agent.name=ddpg``)
    in plain torch on its loss module's tensors. Call :meth:`rebind` after the loss module's
    tensors were replaced (``Agent.load_state_dict`` does)."""

    def __init__(self, agent) -> None:
        if not agent.is_ddpg:
            raise ValueError(f"agent.fast_update supports agent.name=ddpg only, got {agent.cfg.name!r}")
        if agent.cfg.loss_function not in _LOSSES:
            raise ValueError(f"agent.loss_function must be one of {tuple(_LOSSES)}, got {agent.cfg.loss_function!r}")
        self.agent = agent
        critic = agent.critic.module
        if not isinstance(critic, PaperCritic):
            raise ValueError(f"agent.fast_update needs the PaperCritic, got {type(critic).__name__}")
        self._actor_prefixes = _linear_chain(agent.actor[0].module, "the actor MLP")
        self._critic_prefixes = _linear_chain(critic.obs_path, "the critic observation path")
        self.loss_fn = _LOSSES[agent.cfg.loss_function]
        self.gamma = float(agent.cfg.gamma)
        self.rebind()

    def rebind(self) -> None:
        loss = self.agent.loss
        self.online = _Nets(loss.actor_network_params, loss.value_network_params, self._actor_prefixes,
                            self._critic_prefixes)
        self.target = _Nets(loss.target_actor_network_params, loss.target_value_network_params,
                            self._actor_prefixes, self._critic_prefixes)
        self._online_actor = self.online.actor_tensors()
        self._targets = self.target.actor_tensors() + self.target.critic_tensors()
        self._sources = [t.data for t in self._online_actor + self.online.critic_tensors()]
        self._targets = [t.data for t in self._targets]
        self._lerp_weight = 1 - self.agent.target_updater.eps  # SoftUpdate: lerp_(source, 1 - eps)

    def critic_loss(self, obs, action, reward, next_obs, terminated) -> torch.Tensor:
        with torch.no_grad():
            next_q = self.target.q(next_obs, self.target.act(next_obs))
            y = (reward + self.gamma * (~terminated).int() * next_q).squeeze(-1)
        pred = self.online.q(obs, action).squeeze(-1)
        return self.loss_fn(pred, y, reduction="none").mean()  # torchrl: distance_loss, then mean

    def actor_loss(self, obs) -> torch.Tensor:
        return -self.online.q(obs, self.online.act(obs)).squeeze(-1).mean()

    def actor_backward(self, loss: torch.Tensor) -> None:
        torch.autograd.backward(loss, inputs=self._online_actor)  # critic weights get no grads

    @torch.no_grad()
    def soft_update(self) -> None:
        torch._foreach_lerp_(self._targets, self._sources, self._lerp_weight)
