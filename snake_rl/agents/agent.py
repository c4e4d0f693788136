"""DDPG / TD3 / TD3+BC agents assembled from TorchRL parts.

:class:`Agent` holds the paper's actor and critic (:mod:`snake_rl.agents.networks`), the TorchRL
loss (``DDPGLoss`` with target actor and critic, ``TD3Loss`` or ``TD3BCLoss``) with its value
estimator (``make_value_estimator(gamma=...)``), the target networks' ``SoftUpdate`` (tau), one
Adam optimiser per network and the exploration module (:mod:`snake_rl.agents.exploration`).
:meth:`Agent.update` is one gradient step on a replay batch: a critic step, and every
``policy_delay``-th call an actor step followed by the soft target update.

For DDPG and TD3 the update runs by default through :class:`snake_rl.agents.fast_update.FastDDPGUpdate`
and :class:`snake_rl.agents.fast_td3.FastTD3Update` (the same update in plain torch on the loss
module's tensors, tested against the TorchRL-loss path in ``tests/test_agents.py`` and
``tests/test_fast_update.py``); ``fast_update=False`` (or a config field ``agent.fast_update: false``)
uses the TorchRL loss calls. TD3+BC always uses the TorchRL loss.
"""

from __future__ import annotations

from typing import Optional

import warnings
from types import SimpleNamespace

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.data import ReplayBuffer, TensorSpec
from torchrl.data.replay_buffers.samplers import RandomSampler
from torchrl.objectives import DDPGLoss, SoftUpdate, TD3BCLoss, TD3Loss

from snake_rl.agents.exploration import make_exploration
from snake_rl.agents.fast_td3 import FastTD3Update
from snake_rl.agents.fast_update import FastDDPGUpdate
from snake_rl.agents.fused_adam import DirectFusedAdam
from snake_rl.agents.networks import make_actor, make_critic

VALUE_KEY = "state_action_value"
FAST_UPDATES = {"ddpg": FastDDPGUpdate, "td3": FastTD3Update}  # agent.fast_update; td3bc: TorchRL loss only
ADAM_IMPLS = ("fused", "foreach", "loop")
DEFAULT_ADAM_IMPL = "fused"  # torch's fused Adam kernel (CPU too, torch 2.13); faster than torch's CPU default,
# the per-tensor loop: docs/benchmarks.md, "Training throughput against SB3"


def make_adam(params, lr: float, impl: str = DEFAULT_ADAM_IMPL) -> torch.optim.Adam:
    """``torch.optim.Adam(params, lr)`` with the kernel ``impl``: ``fused``, ``foreach`` or ``loop``
    (one tensor at a time). The three compute the same Adam step (up to rounding)."""
    if impl not in ADAM_IMPLS:
        raise ValueError(f"adam_impl must be one of {ADAM_IMPLS}, got {impl!r}")
    kwargs = {"fused": dict(fused=True), "foreach": dict(foreach=True), "loop": dict(foreach=False)}[impl]
    return torch.optim.Adam(params, lr=lr, **kwargs)


def make_loss(agent_cfg, actor, critic, action_spec: TensorSpec):
    """The TorchRL loss of ``agent_cfg.name`` (ddpg, td3, td3bc) with its value estimator set."""
    name = agent_cfg.name
    if name == "ddpg":
        loss = DDPGLoss(actor, critic, loss_function=agent_cfg.loss_function, delay_actor=True, delay_value=True)
    elif name in ("td3", "td3bc"):
        kwargs = dict(
            action_spec=action_spec,
            num_qvalue_nets=agent_cfg.num_qvalue_nets,
            policy_noise=agent_cfg.policy_noise,
            noise_clip=agent_cfg.noise_clip,
            loss_function=agent_cfg.loss_function,
            delay_actor=True,
            delay_qvalue=True,
        )
        loss = TD3Loss(actor, critic, **kwargs) if name == "td3" else TD3BCLoss(actor, critic, alpha=agent_cfg.bc_alpha, **kwargs)
    else:
        raise ValueError(f"agent.name must be one of ('ddpg', 'td3', 'td3bc'), got {name!r}")
    loss.make_value_estimator(gamma=agent_cfg.gamma)
    return loss


class Agent:
    """Actor, critic, loss, target updates, optimisers and exploration for one run.

    Args:
        cfg: the full run config (uses ``cfg.agent`` and ``cfg.network``).
        obs_dim: observation size.
        action_spec: the env's unbatched bounded action spec.
        device: where the networks live.
        dt: the env's sample time (OU's dt when ``agent.ou_dt`` is None).
        fast_update: run DDPG / TD3 updates through :class:`FastDDPGUpdate` / :class:`FastTD3Update`
            (None: ``cfg.agent.fast_update`` when the config has that field, else True; ignored for
            td3bc, which uses the TorchRL loss).
        adam_impl: the Adam kernel of both optimisers (:func:`make_adam`: ``fused``, ``foreach``, ``loop``).
            The fast DDPG / TD3 path with ``fused`` steps them through :class:`DirectFusedAdam`.

    ``cfg.buffer.sample_chunk`` (when the config has it, else 1) is :meth:`update_from`'s default
    number of minibatches per replay sample call.
    """

    def __init__(self, cfg, obs_dim: int, action_spec: TensorSpec, device: torch.device | str = "cpu",
                 dt: Optional[float] = None, fast_update: Optional[bool] = None,
                 adam_impl: str = DEFAULT_ADAM_IMPL) -> None:
        a, n = cfg.agent, cfg.network
        # plain attributes: OmegaConf's attribute access cost ~50 us per read, several per update
        self.cfg = SimpleNamespace(**OmegaConf.to_container(a, resolve=True)) if isinstance(a, DictConfig) else a
        self.device = torch.device(device)
        action_spec = action_spec.to(self.device)
        self.action_spec = action_spec
        self.actor = make_actor(obs_dim, action_spec, n.actor_layers, n.actor_extra_hidden,
                                out_init=float(n.actor_out_init)).to(self.device)
        self.critic = make_critic(obs_dim, int(action_spec.shape[-1]), n.critic_obs_layers,
                                  n.critic_action_layer).to(self.device)
        self.loss = make_loss(a, self.actor, self.critic, action_spec)
        self.is_ddpg = a.name == "ddpg"
        self._critic_params = self.loss.value_network_params if self.is_ddpg else self.loss.qvalue_network_params
        self.target_updater = SoftUpdate(self.loss, tau=a.tau)
        self.actor_opt = make_adam(list(self.loss.actor_network_params.values(True, True)), a.actor_lr, adam_impl)
        self.critic_opt = make_adam(list(self._critic_params.values(True, True)), a.critic_lr, adam_impl)
        self.exploration = make_exploration(a, action_spec, dt=dt, device=self.device)
        self.policy = self.actor if self.exploration is None else TensorDictSequential(self.actor, self.exploration)
        self.n_updates = 0
        self.last_losses: dict[str, float] = {}
        if fast_update is None:
            fast_update = bool(getattr(a, "fast_update", True))
        self.fast = None
        if fast_update and a.name in FAST_UPDATES:
            self.fast = FAST_UPDATES[a.name](self)
        self.adam_impl = adam_impl
        buffer_cfg = getattr(cfg, "buffer", None)  # a run config has it; agent-only configs sample per update
        self.sample_chunk = int(buffer_cfg.sample_chunk) if buffer_cfg is not None and "sample_chunk" in buffer_cfg else 1
        self._bind_direct_adam()

    def _bind_direct_adam(self) -> None:
        """The fast DDPG / TD3 path with fused Adam steps the optimisers from gradient lists
        (:class:`DirectFusedAdam`), skipping ``.grad``, ``zero_grad`` and ``Optimizer.step``'s wrapper."""
        self._direct = None
        if self.fast is not None and self.adam_impl == "fused":
            self._direct = (DirectFusedAdam(self.critic_opt, self.fast.critic_params),
                            DirectFusedAdam(self.actor_opt, self.fast.actor_params))

    # ------------------------------------------------------------------ learning
    def _critic_loss(self, batch: TensorDictBase) -> torch.Tensor:
        if self.is_ddpg:
            return self.loss.loss_value(batch)[0]
        if self.cfg.name == "td3bc":
            return self.loss.qvalue_loss(batch)[0]
        return self.loss.value_loss(batch)[0]

    def _actor_loss(self, batch: TensorDictBase) -> torch.Tensor:
        if self.is_ddpg:
            return self.loss.loss_actor(batch)[0]
        return self.loss.actor_loss(batch)[0]

    def _step(self, opt: torch.optim.Optimizer, loss: torch.Tensor) -> None:
        opt.zero_grad(set_to_none=True)
        loss.backward()
        self._apply(opt)

    def _apply(self, opt: torch.optim.Optimizer) -> None:
        """Clip (``agent.grad_clip``) and apply the gradients in ``opt``'s parameters' ``.grad``."""
        if self.cfg.grad_clip is not None:
            params = [p for group in opt.param_groups for p in group["params"]]
            torch.nn.utils.clip_grad_norm_(params, self.cfg.grad_clip)
        opt.step()

    def _clip(self, grads: list[torch.Tensor]) -> None:
        """``clip_grad_norm_``'s clipping (``agent.grad_clip``) applied to a list of gradients."""
        if self.cfg.grad_clip is not None:
            total = torch.nn.utils.get_total_norm(grads)
            torch._foreach_mul_(grads, torch.clamp(self.cfg.grad_clip / (total + 1e-6), max=1.0))

    def update(self, batch: TensorDictBase) -> dict[str, float]:
        """One gradient update on ``batch``; returns the losses (actor loss of the last actor step)."""
        batch = batch.to(self.device)
        if self.fast is not None:
            nxt = batch.get("next")
            return self.update_tensors(batch.get("observation"), batch.get("action"), nxt.get("reward"),
                                       nxt.get("observation"), nxt.get("terminated"))
        if self.cfg.reward_scale != 1.0:
            batch = batch.clone(False)
            batch.set(("next", "reward"), batch.get(("next", "reward")) * self.cfg.reward_scale)
        critic_loss = self._critic_loss(batch)
        self._step(self.critic_opt, critic_loss)
        self.last_losses["loss_critic"] = float(critic_loss.detach())
        self.n_updates += 1
        if self.n_updates % self.cfg.policy_delay == 0:
            actor_loss = self._actor_loss(batch)
            self._step(self.actor_opt, actor_loss)
            self.target_updater.step()
            self.last_losses["loss_actor"] = float(actor_loss.detach())
        return dict(self.last_losses)

    def _apply_grads(self, which: int, grads: list[torch.Tensor]) -> None:
        """Clip and apply the fast path's gradient list to the critic (``which`` 0) or the actor (1):
        straight into fused Adam (:class:`DirectFusedAdam`), or through ``.grad`` and ``opt.step()``."""
        if self._direct is not None:
            self._clip(grads)
            self._direct[which].step(grads)
            return
        params = self.fast.critic_params if which == 0 else self.fast.actor_params
        for p, g in zip(params, grads):
            p.grad = g
        self._apply(self.critic_opt if which == 0 else self.actor_opt)

    def update_tensors(self, obs: torch.Tensor, action: torch.Tensor, reward: torch.Tensor,
                       next_obs: torch.Tensor, terminated: torch.Tensor) -> dict[str, float]:
        """:meth:`update` on a batch given as tensors (``reward`` unscaled, ``terminated`` bool,
        shapes (n, obs), (n, action), (n, 1), (n, obs), (n, 1)). Fast DDPG / TD3 path only
        (``ValueError`` otherwise): the training loop feeds it slices of one large replay sample."""
        if self.fast is None:
            raise ValueError("Agent.update_tensors needs agent.name=ddpg or td3 with fast_update")
        f = self.fast
        if self.cfg.reward_scale != 1.0:
            reward = reward * self.cfg.reward_scale
        critic_loss, grads = f.critic_grad_list(obs, action, reward, next_obs, terminated)
        self._apply_grads(0, grads)
        self.last_losses["loss_critic"] = critic_loss.item()
        self.n_updates += 1
        if self.n_updates % self.cfg.policy_delay == 0:
            actor_loss, grads = f.actor_grad_list(obs)
            self._apply_grads(1, grads)
            f.soft_update()
            self.last_losses["loss_actor"] = actor_loss.item()
        return dict(self.last_losses)

    def update_from(self, rb: ReplayBuffer, n_updates: int, chunk: Optional[int] = None) -> dict[str, float]:
        """``n_updates`` updates, each on a minibatch of ``agent.batch_size`` transitions from ``rb``;
        returns the last losses.

        With ``rb``'s default ``RandomSampler`` (uniform with replacement) the minibatches of up to
        ``chunk`` updates come from one ``rb.sample(chunk * batch_size)`` call, split in order: the
        same distribution as one ``rb.sample()`` per update (the buffer does not change between the
        updates), without the per-call cost of the buffer's sample machinery. Any other sampler
        (prioritised, slice, ...) is called once per update. ``chunk`` None: :attr:`sample_chunk`."""
        chunk = self.sample_chunk if chunk is None else chunk
        if n_updates < 0 or chunk < 1:
            raise ValueError(f"update_from needs n_updates >= 0 and chunk >= 1, got {n_updates}, {chunk}")
        bs = int(self.cfg.batch_size)
        losses = dict(self.last_losses)
        if type(rb.sampler) is not RandomSampler or chunk == 1:
            for _ in range(n_updates):
                losses = self.update(rb.sample(bs))
            return losses
        done = 0
        while done < n_updates:
            k = min(chunk, n_updates - done)
            with warnings.catch_warnings():  # the buffer's own batch_size differs on purpose here
                warnings.filterwarnings("ignore", message="Got conflicting batch_sizes")
                big = rb.sample(k * bs).to(self.device)
            if self.fast is not None:
                nxt = big.get("next")
                tensors = (big.get("observation"), big.get("action"), nxt.get("reward"), nxt.get("observation"),
                           nxt.get("terminated"))
                for i in range(k):
                    losses = self.update_tensors(*(t[i * bs:(i + 1) * bs] for t in tensors))
            else:
                for part in big.split(bs):
                    losses = self.update(part)
            done += k
        return losses

    # ------------------------------------------------------------------ inspection
    @torch.no_grad()
    def q_value(self, td: TensorDictBase) -> torch.Tensor:
        """Q(s, actor(s)) of the current (first) critic for the observations in ``td``, in reward
        units (divided by ``agent.reward_scale``); shape (*batch,)."""
        td = self.actor(td.select("observation").to(self.device))
        if self.is_ddpg:
            q = self.critic(td).get(VALUE_KEY).squeeze(-1)
        else:
            with self._critic_params[0].to_module(self.critic):
                q = self.critic(td).get(VALUE_KEY).squeeze(-1)
        return q / self.cfg.reward_scale

    # ------------------------------------------------------------------ state
    def state_dict(self) -> dict:
        state = {
            "loss": self.loss.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "n_updates": self.n_updates,
            "last_losses": dict(self.last_losses),
        }
        if self.exploration is not None:
            state["exploration"] = self.exploration.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        self.loss.load_state_dict(state["loss"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        if self.fast is not None:
            self.fast.rebind()
            self._bind_direct_adam()
        self.n_updates = int(state["n_updates"])
        self.last_losses = dict(state["last_losses"])
        if self.exploration is not None:
            self.exploration.load_state_dict(state["exploration"])
