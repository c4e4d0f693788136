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


def _relu_grad(grad: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
    """grad * (out > 0) for out = relu(.) in one kernel (autograd's ReLU backward)."""
    return torch.ops.aten.threshold_backward(grad, out, 0)


def _mlp(x: torch.Tensor, layers: list[tuple[torch.Tensor, torch.Tensor]]) -> torch.Tensor:
    for w, b in layers[:-1]:
        x = torch.relu(F.linear(x, w, b))
    w, b = layers[-1]
    return F.linear(x, w, b)


def _get(td, name: str) -> torch.Tensor:
    """The tensor of dotted parameter ``name`` in a (TensorDictParams) parameter tree."""
    return td.get(tuple(name.split(".")))


def _lin(td, prefix: str) -> tuple[torch.Tensor, torch.Tensor]:
    """(weight, bias) of the Linear layer at ``prefix``."""
    return _get(td, prefix + ".weight"), _get(td, prefix + ".bias")


class _Nets:
    """Parameter tensors of one (actor, critic) pair, taken from TensorDictParams by name."""

    def __init__(self, actor_params, critic_params, actor_prefixes, critic_obs_prefixes):
        self.actor = [_lin(actor_params, f"module.0.module.{p}") for p in actor_prefixes]
        self.low = _get(actor_params, "module.1.action_low")
        self.high = _get(actor_params, "module.1.action_high")
        self.critic_obs = [_lin(critic_params, f"module.obs_path.{p}") for p in critic_obs_prefixes]
        self.critic_action = _lin(critic_params, "module.action_path")
        self.critic_head = _lin(critic_params, "module.head.1")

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

    AGENT_NAME = "ddpg"  # the agent.name this update implements (FastTD3Update: "td3")

    def __init__(self, agent) -> None:
        if agent.cfg.name != self.AGENT_NAME:
            raise ValueError(f"{type(self).__name__} supports agent.name={self.AGENT_NAME} only, got {agent.cfg.name!r}")
        if agent.cfg.loss_function not in _LOSSES:
            raise ValueError(f"agent.loss_function must be one of {tuple(_LOSSES)}, got {agent.cfg.loss_function!r}")
        self.agent = agent
        critic = agent.critic.module
        if not isinstance(critic, PaperCritic):
            raise ValueError(f"agent.fast_update needs the PaperCritic, got {type(critic).__name__}")
        self._actor_prefixes = _linear_chain(agent.actor[0].module, "the actor MLP")
        self._critic_prefixes = _linear_chain(critic.obs_path, "the critic observation path")
        self.loss_kind = agent.cfg.loss_function
        self.loss_fn = _LOSSES[self.loss_kind]
        self.gamma = float(agent.cfg.gamma)
        self.rebind()

    def rebind(self) -> None:
        loss = self.agent.loss
        self.online = _Nets(loss.actor_network_params, loss.value_network_params, self._actor_prefixes,
                            self._critic_prefixes)
        self.target = _Nets(loss.target_actor_network_params, loss.target_value_network_params,
                            self._actor_prefixes, self._critic_prefixes)
        self._online_actor = self.online.actor_tensors()
        self._online_critic = self.online.critic_tensors()
        self._targets = self.target.actor_tensors() + self.target.critic_tensors()
        self._sources = [t.data for t in self._online_actor + self.online.critic_tensors()]
        self._targets = [t.data for t in self._targets]
        self._lerp_weight = 1 - self.agent.target_updater.eps  # SoftUpdate: lerp_(source, 1 - eps)

    # ---------------------------------------------------------------- reference (autograd) form
    def critic_loss(self, obs, action, reward, next_obs, terminated) -> torch.Tensor:
        """The critic loss as an autograd graph (used by the tests to check :meth:`critic_grads`)."""
        y = self.target_value(reward, next_obs, terminated)
        pred = self.online.q(obs, action).squeeze(-1)
        return self.loss_fn(pred, y, reduction="none").mean()  # torchrl: distance_loss, then mean

    def actor_loss(self, obs) -> torch.Tensor:
        """The actor loss as an autograd graph (used by the tests to check :meth:`actor_grads`)."""
        return -self.online.q(obs, self.online.act(obs)).squeeze(-1).mean()

    @torch.no_grad()
    def target_value(self, reward, next_obs, terminated) -> torch.Tensor:
        """TD(0) target r + gamma * (1 - terminated) * Q'(s', mu'(s')), shape (n,)."""
        next_q = self.target.q(next_obs, self.target.act(next_obs))
        return (reward + self.gamma * (~terminated).int() * next_q).squeeze(-1)

    # ---------------------------------------------------------------- hand-written backward
    @torch.no_grad()
    def _critic_forward(self, obs, action):
        net = self.online
        xs = [obs]
        for w, b in net.critic_obs[:-1]:
            xs.append(torch.relu(F.linear(xs[-1], w, b)))
        h = torch.relu(F.linear(xs[-1], *net.critic_obs[-1]) + F.linear(action, *net.critic_action))
        return xs, h, F.linear(h, *net.critic_head)

    @torch.no_grad()
    def _critic_backward_to_h(self, dq, h):
        """dL/dz of the critic's pre-ReLU sum z (h = relu(z)) and the head's weight/bias grads."""
        wh = self.online.critic_head[0]
        gz = _relu_grad(dq @ wh, h)
        return gz, dq.t() @ h, dq.sum(0)

    @torch.no_grad()
    def critic_grads(self, obs, action, reward, next_obs, terminated) -> torch.Tensor:
        """Sets ``.grad`` of the online critic tensors to d(critic loss); returns the loss."""
        loss, grads = self.critic_grad_list(obs, action, reward, next_obs, terminated)
        for t, g in zip(self._online_critic, grads):
            t.grad = g
        return loss

    @torch.no_grad()
    def critic_grad_list(self, obs, action, reward, next_obs, terminated) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """The critic loss and its gradients, one per tensor of :attr:`critic_params` (same order)."""
        y = self.target_value(reward, next_obs, terminated)
        xs, h, q = self._critic_forward(obs, action)
        d = q.squeeze(-1) - y
        n = d.shape[0]
        kind = self.loss_kind
        if kind == "l2":
            loss, dd = d.square().mean(), d * (2.0 / n)
        elif kind == "l1":
            loss, dd = d.abs().mean(), d.sign() / n
        else:  # smooth_l1, beta 1
            a = d.abs()
            loss = torch.where(a < 1, 0.5 * d * d, a - 0.5).mean()
            dd = d.clamp(-1.0, 1.0) / n
        gz, gwh, gbh = self._critic_backward_to_h(dd.unsqueeze(-1), h)
        net = self.online
        wa, ba = net.critic_action
        grads = {id(wa): gz.t() @ action, id(ba): gz.sum(0), id(net.critic_head[0]): gwh, id(net.critic_head[1]): gbh}
        g = gz
        for i in range(len(net.critic_obs) - 1, -1, -1):
            w, b = net.critic_obs[i]
            grads[id(w)], grads[id(b)] = g.t() @ xs[i], g.sum(0)
            if i > 0:
                g = _relu_grad(g @ w, xs[i])
        return loss, [grads[id(t)] for t in self._online_critic]

    @torch.no_grad()
    def actor_grads(self, obs) -> torch.Tensor:
        """Sets ``.grad`` of the online actor tensors to d(-mean Q(s, mu(s))) (critic fixed);
        returns the loss."""
        loss, grads = self.actor_grad_list(obs)
        for t, g in zip(self._online_actor, grads):
            t.grad = g
        return loss

    @torch.no_grad()
    def actor_grad_list(self, obs) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """The actor loss -mean Q(s, mu(s)) (critic fixed) and its gradients, one per tensor of
        :attr:`actor_params` (same order)."""
        net = self.online
        xs = [obs]
        for w, b in net.actor[:-1]:
            xs.append(torch.relu(F.linear(xs[-1], w, b)))
        t = F.linear(xs[-1], *net.actor[-1]).tanh()
        half = (net.high - net.low) / 2
        action = net.low + (net.high - net.low) * (t + 1) / 2
        _, h, q = self._critic_forward(obs, action)
        n = q.shape[0]
        dq = torch.full_like(q, -1.0 / n)
        gz, _, _ = self._critic_backward_to_h(dq, h)
        g = (gz @ net.critic_action[0]).mul_(half).mul_(1 - t * t)  # d/du of low + (high-low)(tanh u + 1)/2
        grads = [None] * (2 * len(net.actor))
        for i in range(len(net.actor) - 1, -1, -1):
            w, b = net.actor[i]
            grads[2 * i], grads[2 * i + 1] = g.t() @ xs[i], g.sum(0)
            if i > 0:
                g = _relu_grad(g @ w, xs[i])
        return -q.mean(), grads

    @property
    def critic_params(self) -> list[torch.Tensor]:
        """The online critic tensors, in the order of :meth:`critic_grad_list`'s gradients."""
        return list(self._online_critic)

    @property
    def actor_params(self) -> list[torch.Tensor]:
        """The online actor tensors (weights and biases), in the order of :meth:`actor_grad_list`'s gradients."""
        return list(self._online_actor)

    @torch.no_grad()
    def soft_update(self) -> None:
        torch._foreach_lerp_(self._targets, self._sources, self._lerp_weight)
