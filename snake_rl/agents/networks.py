"""The paper's actor and critic networks, as TorchRL TensorDictModules.

Critic (paper, Figure 5): the observation path FC128-ReLU-FC200 and the action path FC200 are
added, then ReLU and FC1 give Q(s, a). Actor (Figure 6): FC128-ReLU-FC200-ReLU-FC(action)-tanh,
then a scale layer; here the tanh and the scale are a :class:`torchrl.modules.TanhModule` that maps
(-1, 1) onto the action spec's [low, high] (for torques of +-5 N m: a scale of 5 and no offset;
for a workspace box: scale (high - low) / 2 and offset (high + low) / 2). Optional extra actor
hidden layers (the paper's ablation: one of 150 units, ReLU) go after the base layers.
"""

from __future__ import annotations

from typing import Sequence

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.data import TensorSpec
from torchrl.modules import TanhModule, ValueOperator

OBS_KEY = "observation"
ACTION_KEY = "action"
ACTION_PARAM_KEY = "action_preact"  # actor output before tanh-scale


def mlp(in_features: int, widths: Sequence[int], out_features: int | None = None) -> nn.Sequential:
    """Linear-ReLU blocks of the given widths, then an optional final Linear without activation."""
    layers: list[nn.Module] = []
    last = in_features
    for w in widths:
        layers += [nn.Linear(last, int(w)), nn.ReLU()]
        last = int(w)
    if out_features is not None:
        layers.append(nn.Linear(last, out_features))
    return nn.Sequential(*layers)


class PaperCritic(nn.Module):
    """Q(s, a) = FC1(ReLU(obs_path(s) + FC(a))) with obs_path = FC-ReLU-...-FC (no final ReLU).

    Args:
        obs_dim, action_dim: input sizes.
        obs_layers: widths of the observation path (paper: [128, 200]); ReLU between them only.
        action_layer: width of the action path's single FC (paper: 200); equals obs_layers[-1].
    """

    def __init__(
        self, obs_dim: int, action_dim: int, obs_layers: Sequence[int] = (128, 200), action_layer: int = 200
    ) -> None:
        super().__init__()
        obs_layers = [int(w) for w in obs_layers]
        if not obs_layers or int(action_layer) != obs_layers[-1]:
            raise ValueError(f"critic action_layer ({action_layer}) must equal the last obs layer ({obs_layers})")
        self.obs_path = mlp(obs_dim, obs_layers[:-1], obs_layers[-1])
        self.action_path = nn.Linear(action_dim, int(action_layer))
        self.head = nn.Sequential(nn.ReLU(), nn.Linear(int(action_layer), 1))

    def forward(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.head(self.obs_path(observation) + self.action_path(action))


def make_actor(
    obs_dim: int,
    action_spec: TensorSpec,
    layers: Sequence[int] = (128, 200),
    extra_hidden: Sequence[int] = (),
    out_init: float = 0.0,
) -> TensorDictSequential:
    """Deterministic actor: MLP (``layers`` + ``extra_hidden``, ReLU each) -> FC(action) -> tanh-scale.

    ``action_spec`` is the unbatched bounded action spec (shape ``(action_dim,)``); its bounds set
    the tanh-scale layer. Reads ``observation``, writes ``action``. ``out_init`` > 0: the output
    layer's weights and bias uniform in [-out_init, out_init] (0: PyTorch's default).
    """
    if len(action_spec.shape) != 1:
        raise ValueError(f"make_actor needs an unbatched 1-d action spec, got shape {tuple(action_spec.shape)}")
    action_dim = int(action_spec.shape[-1])
    net = mlp(obs_dim, [*layers, *extra_hidden], action_dim)
    if out_init < 0:
        raise ValueError(f"out_init must be >= 0, got {out_init}")
    if out_init > 0:
        torch.nn.init.uniform_(net[-1].weight, -out_init, out_init)
        torch.nn.init.uniform_(net[-1].bias, -out_init, out_init)
    body = TensorDictModule(net, in_keys=[OBS_KEY], out_keys=[ACTION_PARAM_KEY])
    scale = TanhModule(in_keys=[ACTION_PARAM_KEY], out_keys=[ACTION_KEY], spec=action_spec)
    return TensorDictSequential(body, scale)


def make_critic(
    obs_dim: int, action_dim: int, obs_layers: Sequence[int] = (128, 200), action_layer: int = 200
) -> ValueOperator:
    """The paper's critic as a :class:`ValueOperator` reading (observation, action),
    writing ``state_action_value``."""
    return ValueOperator(PaperCritic(obs_dim, action_dim, obs_layers, action_layer), in_keys=[OBS_KEY, ACTION_KEY])


def linear_widths(module: nn.Module) -> list[tuple[int, int]]:
    """(in_features, out_features) of every nn.Linear in ``module``, in registration order."""
    return [(m.in_features, m.out_features) for m in module.modules() if isinstance(m, nn.Linear)]
