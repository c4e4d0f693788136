"""Structured configs of ``python -m snake_rl.train``: the schema behind ``conf/``.

Every YAML file under ``conf/`` is merged onto the dataclasses below, registered in Hydra's
ConfigStore, so OmegaConf rejects an unknown key or a wrongly typed value when the config is
composed (the error names the full key, e.g. ``agent.actor_lr``). Ranges and cross-field rules
are checked by :func:`validate`, which the entry point calls before doing any work.

Schema nodes (ConfigStore):

- ``base_config``: :class:`Config`, the schema of ``conf/config.yaml``;
- group ``env``: ``snake_arm_schema`` (:class:`SnakeArmEnvConfig`); a second env kind adds its
  own dataclass derived from :class:`EnvConfig` with :func:`register_env_schema` (the data-driven
  env adds ``dataset_tracking_schema``) and ``conf/env/<kind>.yaml`` starts with
  ``defaults: [<kind>_schema, _self_]``;
- groups ``agent``, ``network``, ``buffer``, ``logger``: ``<group>_schema``.

An env kind can also register a range check with :func:`register_env_validator`.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Sequence

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf

AGENTS = ("ddpg", "td3", "td3bc")
EXPLORATIONS = ("ou", "gaussian", "none")
LOSS_FUNCTIONS = ("l1", "l2", "smooth_l1")
STORAGES = ("lazy_tensor", "lazy_memmap")
LOGGERS = ("csv", "wandb")


class ConfigError(ValueError):
    """A config value out of its allowed range; the message names the field."""


# --------------------------------------------------------------------------- env group
@dataclass
class EnvConfig:
    """Base of every env config: ``kind`` selects the env factory, evaluator and schema."""

    kind: str = MISSING


def _snake_arm_defaults() -> Dict[str, Any]:
    """SnakeArmConfig's defaults, so this schema follows the env's (tuples as lists)."""
    from snake_rl.envs.config import SnakeArmConfig

    out = {}
    for f in dataclasses.fields(SnakeArmConfig):
        v = f.default
        out[f.name] = list(v) if isinstance(v, tuple) else v
    return out


_ENV_D = _snake_arm_defaults()


def _list(name: str):
    return field(default_factory=lambda: list(_ENV_D[name]))


@dataclass
class SnakeArmEnvConfig(EnvConfig):
    """The model-based snake arm (``snake_rl.envs.SnakeEnv``); each field is the SnakeEnv option of
    the same name, with its default (documented in :class:`snake_rl.envs.SnakeArmConfig`); ranges
    are ``[lo, hi]``, vectors per coordinate go through ``extra``.

    The env's defaults are the paper's Section 3 task: a 2-link arm (4 coordinates, observation
    of 8), torque actions bounded by ``tau_max`` = 5 N m, 200 steps of 0.05 s per episode, reward
    weights 7 (angles) and 1 (speeds). ``dtype`` is the env's float type; ``extra`` passes further
    SnakeEnv options unchanged (e.g. per-coordinate vectors: ``+env.extra.tau_max=[5,5,2,2]``).
    """

    kind: str = "snake_arm"
    n_links: int = _ENV_D["n_links"]
    dt: float = _ENV_D["dt"]
    max_steps: int = _ENV_D["max_steps"]
    tau_max: float = _ENV_D["tau_max"]
    q_target: float = _ENV_D["q_target"]
    q_target_range: Optional[List[float]] = None
    w_q: float = _ENV_D["w_q"]
    w_qd: float = _ENV_D["w_qd"]
    w_tau: float = _ENV_D["w_tau"]
    init_q_range: List[float] = _list("init_q_range")
    init_qd_range: List[float] = _list("init_qd_range")
    qd_max: float = _ENV_D["qd_max"]
    divergence_penalty: float = _ENV_D["divergence_penalty"]
    extra_obs: List[str] = _list("extra_obs")
    link_length: float = _ENV_D["link_length"]
    link_mass: float = _ENV_D["link_mass"]
    gravity: float = _ENV_D["gravity"]
    armature: float = _ENV_D["armature"]
    damping: float = _ENV_D["damping"]
    kinematics: str = _ENV_D["kinematics"]
    integrator: str = _ENV_D["integrator"]
    substeps: int = _ENV_D["substeps"]
    disturbance: str = _ENV_D["disturbance"]
    disturbance_scale: float = _ENV_D["disturbance_scale"]
    disturbance_hold: int = _ENV_D["disturbance_hold"]
    mass_scale_range: List[float] = _list("mass_scale_range")
    length_scale_range: List[float] = _list("length_scale_range")
    wrap_angles: bool = _ENV_D["wrap_angles"]
    dtype: str = "float32"
    extra: Dict[str, Any] = field(default_factory=dict)


def snake_arm_options(env: Any) -> dict:
    """The SnakeEnv keyword options of a ``snake_arm`` env config (without kind, dtype, extra)."""
    d = OmegaConf.to_container(env, resolve=True) if isinstance(env, DictConfig) else dict(env)
    extra = dict(d.pop("extra", {}) or {})
    for key in ("kind", "dtype"):
        d.pop(key, None)
    d.update(extra)
    return d


# --------------------------------------------------------------------------- other groups
@dataclass
class AgentConfig:
    """Learner and exploration settings (one schema for ddpg, td3, td3bc).

    ``tau`` is the soft-update coefficient of the target networks (paper: 0.01; MATLAB's
    default 1e-3 is ``agent.tau=0.001``). ``policy_delay`` updates the actor (and the targets)
    every k critic updates (TD3's 2; DDPG's 1). ``fast_update`` (DDPG and TD3) runs the update as plain
    torch on the ``DDPGLoss`` / ``TD3Loss`` tensors (tested equal to the TorchRL-loss path; false: the
    loss module; td3bc always uses the loss module).
    ``reward_scale`` multiplies the rewards the losses
    see (not the logged ones; the logged Q0 is divided by it back to reward units; the paper and
    MATLAB: 1). OU defaults are MATLAB's (mean attraction
    ``ou_theta`` 0.15, ``ou_sigma`` 0.3, no annealing: ``ou_eps_init == ou_eps_end``); ``ou_dt``
    of ``None`` uses the env's sample time when the env config has a ``dt`` field, else 1.
    """

    name: str = "ddpg"
    actor_lr: float = 1e-3
    critic_lr: float = 5e-4
    gamma: float = 0.99
    tau: float = 0.01
    batch_size: int = 64
    loss_function: str = "l2"
    policy_delay: int = 1
    grad_clip: Optional[float] = None
    reward_scale: float = 1.0
    fast_update: bool = True
    exploration: str = "ou"
    ou_theta: float = 0.15
    ou_sigma: float = 0.3
    ou_mu: float = 0.0
    ou_dt: Optional[float] = None
    ou_eps_init: float = 1.0
    ou_eps_end: float = 1.0
    ou_annealing_steps: int = 1
    gauss_sigma_init: float = 0.5
    gauss_sigma_end: float = 0.1
    gauss_annealing_steps: int = 100_000
    # TD3 / TD3+BC target policy smoothing (absolute action units) and TD3+BC's alpha.
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    num_qvalue_nets: int = 2
    bc_alpha: float = 2.5


@dataclass
class NetworkConfig:
    """The paper's networks; sizes are the hidden widths.

    Critic: observation path ``critic_obs_layers`` (FC128-ReLU-FC200), action path one FC of
    ``critic_action_layer`` (200) units, added, ReLU, FC1. Actor: ``actor_layers`` (FC128-ReLU-
    FC200-ReLU), then ``actor_extra_hidden`` (the paper's ablation: ``[150]``, each with ReLU),
    then FC(action)-tanh-scale to the action spec's bounds. ``actor_out_init``: 0 keeps PyTorch's
    default init of the actor's output layer; a value > 0 draws its weights and bias uniformly in
    [-value, value] (DDPG, Lillicrap et al. 2015: 3e-3), so the untrained actor outputs ~0.
    """

    critic_obs_layers: List[int] = field(default_factory=lambda: [128, 200])
    critic_action_layer: int = 200
    actor_layers: List[int] = field(default_factory=lambda: [128, 200])
    actor_extra_hidden: List[int] = field(default_factory=list)
    actor_out_init: float = 0.0


@dataclass
class BufferConfig:
    """Replay buffer: ``capacity`` transitions in a ``lazy_tensor`` (RAM) or ``lazy_memmap`` storage.
    ``sample_chunk``: minibatches drawn per buffer sample call (uniform with replacement, so the
    same distribution as one call per update; :meth:`snake_rl.agents.Agent.update_from`)."""

    capacity: int = 1_000_000
    storage: str = "lazy_tensor"
    sample_chunk: int = 256


@dataclass
class LoggerConfig:
    """``backend``: ``csv`` (TorchRL CSVLogger) or ``wandb`` (offline unless ``offline=false``)."""

    backend: str = "csv"
    project: str = "snake_rl"
    offline: bool = True
    entity: Optional[str] = None
    group: Optional[str] = None
    tags: List[str] = field(default_factory=list)


@dataclass
class TrainConfig:
    """The training loop.

    An iteration runs ``num_envs`` batched envs for one full episode each (``max_steps`` of the
    env), stores the transitions and performs ``updates_per_batch`` gradient updates.
    ``episodes`` is the budget of completed episodes counted over all envs; the run stops at the
    first iteration boundary where the count reaches it (so it may end up to ``num_envs - 1``
    episodes over) or when an episode reward reaches ``stop_reward`` (the paper's rule: 0).
    Updates start once the buffer holds ``warmup_frames`` transitions (at least a batch).
    ``eval_at`` lists episode counts at which the greedy actor is evaluated on ``eval_envs``
    random starts (0 = before training). ``checkpoint_every`` is in episodes (0 = only at the end).
    ``keep_best``: after every evaluation whose score beats all earlier ones (the env kind's
    score: ``eval_reward`` for ``snake_arm``, ``-mean_error`` for ``dataset_tracking``) the agent
    is written atomically to ``checkpoints/best.pt`` (greedy policies fluctuate between evaluations,
    so the last actor is not always the best one).
    ``offline=true`` (td3bc): no collector; an episode is ``updates_per_episode`` updates on the
    env kind's data set, followed by one greedy episode on ``num_envs`` envs for the reward.
    ``stop_after_episodes`` (tests): stop like a killed run after that many episodes, after the
    checkpoint, without the final checkpoint, figures or summary.
    """

    episodes: int = 200
    num_envs: int = 16
    updates_per_batch: int = 200
    warmup_frames: int = 512
    eval_at: List[int] = field(default_factory=lambda: [0])
    eval_envs: int = 16
    eval_final: bool = True
    checkpoint_every: int = 100
    keep_best: bool = True
    avg_window: int = 5
    stop_reward: Optional[float] = None
    offline: bool = False
    updates_per_episode: int = 100
    stop_after_episodes: Optional[int] = None
    settle_tol: float = 0.05
    progress: bool = True
    plots: bool = True


@dataclass
class Config:
    """Top level: ``seed``, ``device``, ``resume`` (continue the run in ``hydra.run.dir`` from its
    last checkpoint), ``num_threads`` (torch intra-op threads; 0 = torch's default) and
    ``run_name`` (a name for the logs and the output folder; experiment files set it)."""

    seed: int = 0
    device: str = "cpu"
    resume: bool = False
    num_threads: int = 1
    run_name: str = "default"
    env: EnvConfig = MISSING
    agent: AgentConfig = field(default_factory=AgentConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    buffer: BufferConfig = field(default_factory=BufferConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    train: TrainConfig = field(default_factory=TrainConfig)


# --------------------------------------------------------------------------- registration
_ENV_VALIDATORS: Dict[str, Callable[[DictConfig], None]] = {}


def register_env_schema(kind: str, node: type) -> None:
    """Store ``node`` (an :class:`EnvConfig` subclass) as ``env/<kind>_schema`` in the ConfigStore."""
    if not issubclass(node, EnvConfig):
        raise TypeError(f"env schema for {kind!r} must derive from EnvConfig, got {node!r}")
    ConfigStore.instance().store(group="env", name=f"{kind}_schema", node=node)


def register_env_validator(kind: str, fn: Callable[[DictConfig], None]) -> None:
    """Range check of ``cfg.env`` for env ``kind``: ``fn(env_cfg)`` raises :class:`ConfigError`."""
    _ENV_VALIDATORS[kind] = fn


def register_configs() -> None:
    """Register the schema nodes (idempotent); called on import of this module."""
    cs = ConfigStore.instance()
    cs.store(name="base_config", node=Config)
    register_env_schema("snake_arm", SnakeArmEnvConfig)
    cs.store(group="agent", name="agent_schema", node=AgentConfig)
    cs.store(group="network", name="network_schema", node=NetworkConfig)
    cs.store(group="buffer", name="buffer_schema", node=BufferConfig)
    cs.store(group="logger", name="logger_schema", node=LoggerConfig)


# --------------------------------------------------------------------------- validation
def _check_device_available(dev: str) -> None:
    """``device`` names hardware this torch build and machine have (before any work starts)."""
    import torch

    if dev.startswith("cuda"):
        n = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if n == 0:
            raise ConfigError(f"config field device must be cpu here: {dev!r} was asked for, but this torch "
                              f"build or machine has no CUDA device (torch {torch.__version__})")
        index = dev.partition(":")[2]
        _need(index == "" or (index.isdigit() and int(index) < n), "device", f"cuda or cuda:N with 0 <= N < {n}", dev)
    elif dev == "mps" and not torch.backends.mps.is_available():
        raise ConfigError("config field device must be cpu here: 'mps' was asked for, but MPS is not available")


def _need(ok: bool, name: str, allowed: str, value: Any) -> None:
    if not ok:
        raise ConfigError(f"config field {name} must be {allowed}, got {value!r}")


def _pos_int(cfg: Any, name: str, key: str, minimum: int = 1) -> None:
    v = cfg[key]
    _need(isinstance(v, int) and not isinstance(v, bool) and v >= minimum, f"{name}.{key}", f"an integer >= {minimum}", v)


def _float_range(cfg: Any, name: str, key: str, lo: float, hi: float, *, lo_open=False, hi_open=False) -> None:
    v = cfg[key]
    ok = isinstance(v, (int, float)) and math.isfinite(v)
    ok = ok and (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    interval = f"{'(' if lo_open else '['}{lo}, {hi}{')' if hi_open else ']'}"
    _need(ok, f"{name}.{key}", f"a finite number in {interval}", v)


def _choice(cfg: Any, name: str, key: str, choices: tuple) -> None:
    _need(cfg[key] in choices, f"{name}.{key}", f"one of {choices}", cfg[key])


def _layers(cfg: Any, name: str, key: str, allow_empty: bool) -> None:
    v = list(cfg[key])
    ok = (allow_empty or len(v) > 0) and all(isinstance(x, int) and x >= 1 for x in v)
    _need(ok, f"{name}.{key}", "a list of integers >= 1" + ("" if allow_empty else " (non-empty)"), v)


def _validate_snake_arm(env: DictConfig) -> None:
    """Range checks of SnakeArmConfig itself (its ValueError names the option), as env.<option>."""
    from snake_rl.envs.config import SnakeArmConfig

    _choice(env, "env", "dtype", ("float32", "float64"))
    options = snake_arm_options(env)
    unknown = sorted(set(options) - set(SnakeArmConfig.option_names()))
    _need(not unknown, "env.extra", f"SnakeEnv options among {SnakeArmConfig.option_names()}", unknown)
    try:
        SnakeArmConfig(**options)
    except ValueError as exc:
        raise ConfigError(f"config field env.{exc}") from exc


register_env_validator("snake_arm", _validate_snake_arm)


def _check_schema(node: Any, path: str) -> None:
    """Unknown keys that Hydra's ``+key=value`` appended despite the schema (it opens the struct)."""
    if not isinstance(node, DictConfig):
        return
    schema = OmegaConf.get_type(node)
    if dataclasses.is_dataclass(schema):
        allowed = {f.name for f in dataclasses.fields(schema)}
        for key in node.keys():
            full = f"{path}{key}"
            _need(key in allowed, full, f"a field of {schema.__name__} (one of {sorted(allowed)})", "an unknown key")
    for key in node.keys():
        if key != "extra":  # env.extra: free SnakeEnv options, checked by the env kind
            _check_schema(node._get_node(key), f"{path}{key}.")


def validate(cfg: DictConfig) -> DictConfig:
    """Check keys, ranges and cross-field rules of a composed config; raise :class:`ConfigError`.

    Types and unknown keys are checked by the structured schema at composition; keys appended
    with ``+key=value`` (which Hydra lets through) are refused here. Returns ``cfg``.
    """
    _check_schema(cfg, "")
    _need(isinstance(cfg.seed, int) and 0 <= cfg.seed < 2**32, "seed", "an integer in [0, 2**32)", cfg.seed)
    dev = str(cfg.device)
    _need(dev == "cpu" or dev == "cuda" or dev.startswith("cuda:") or dev == "mps", "device", "cpu, cuda, cuda:N or mps", dev)
    _check_device_available(dev)
    _need(cfg.num_threads >= 0, "num_threads", "an integer >= 0", cfg.num_threads)

    kind = cfg.env.kind
    _need(kind in _ENV_VALIDATORS, "env.kind", f"one of the registered kinds {tuple(sorted(_ENV_VALIDATORS))}", kind)
    _ENV_VALIDATORS[kind](cfg.env)

    a = cfg.agent
    _choice(a, "agent", "name", AGENTS)
    _choice(a, "agent", "exploration", EXPLORATIONS)
    _choice(a, "agent", "loss_function", LOSS_FUNCTIONS)
    for key in ("actor_lr", "critic_lr") + (("ou_dt",) if a.ou_dt is not None else ()):
        _float_range(a, "agent", key, 0.0, math.inf, lo_open=True, hi_open=True)
    _float_range(a, "agent", "gamma", 0.0, 1.0)
    _float_range(a, "agent", "tau", 0.0, 1.0, lo_open=True)
    _float_range(a, "agent", "reward_scale", 0.0, math.inf, lo_open=True, hi_open=True)
    for key in ("batch_size", "policy_delay", "ou_annealing_steps", "gauss_annealing_steps"):
        _pos_int(a, "agent", key)
    _pos_int(a, "agent", "num_qvalue_nets")
    if a.grad_clip is not None:
        _float_range(a, "agent", "grad_clip", 0.0, math.inf, lo_open=True, hi_open=True)
    for key in ("ou_theta", "ou_sigma", "ou_eps_init", "ou_eps_end", "gauss_sigma_init", "gauss_sigma_end",
                "policy_noise", "noise_clip", "bc_alpha"):
        _float_range(a, "agent", key, 0.0, math.inf, hi_open=True)
    _need(a.ou_eps_end <= a.ou_eps_init, "agent.ou_eps_end", f"<= agent.ou_eps_init ({a.ou_eps_init})", a.ou_eps_end)
    _need(a.gauss_sigma_end <= a.gauss_sigma_init, "agent.gauss_sigma_end",
          f"<= agent.gauss_sigma_init ({a.gauss_sigma_init})", a.gauss_sigma_end)

    n = cfg.network
    _layers(n, "network", "critic_obs_layers", allow_empty=False)
    _layers(n, "network", "actor_layers", allow_empty=False)
    _layers(n, "network", "actor_extra_hidden", allow_empty=True)
    _need(n.actor_out_init >= 0, "network.actor_out_init", "a float >= 0", n.actor_out_init)
    _pos_int(n, "network", "critic_action_layer")
    _need(n.critic_action_layer == n.critic_obs_layers[-1], "network.critic_action_layer",
          f"equal to the last critic_obs_layers width ({n.critic_obs_layers[-1]}) so the paths can be added",
          n.critic_action_layer)

    _pos_int(cfg.buffer, "buffer", "capacity")
    _choice(cfg.buffer, "buffer", "storage", STORAGES)
    _pos_int(cfg.buffer, "buffer", "sample_chunk")
    _choice(cfg.logger, "logger", "backend", LOGGERS)

    t = cfg.train
    for key in ("episodes", "num_envs", "eval_envs", "avg_window", "updates_per_episode"):
        _pos_int(t, "train", key)
    for key in ("updates_per_batch", "warmup_frames", "checkpoint_every"):
        _pos_int(t, "train", key, 0)
    _need(all(isinstance(e, int) and 0 <= e <= t.episodes for e in t.eval_at), "train.eval_at",
          f"a list of episode counts in [0, train.episodes={t.episodes}]", list(t.eval_at))
    if t.stop_after_episodes is not None:
        _need(1 <= t.stop_after_episodes < t.episodes, "train.stop_after_episodes",
              f"an integer in [1, train.episodes={t.episodes})", t.stop_after_episodes)
    if t.stop_reward is not None:
        _float_range(t, "train", "stop_reward", -math.inf, math.inf, lo_open=True, hi_open=True)
    _float_range(t, "train", "settle_tol", 0.0, math.inf, lo_open=True, hi_open=True)
    if t.offline:
        _need(a.name == "td3bc", "train.offline", "used with agent=td3bc (offline learning)", f"agent.name={a.name}")
    return cfg


CONF_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "conf")


def compose(overrides: Sequence[str] = (), config_name: str = "config") -> DictConfig:
    """Compose ``conf/<config_name>.yaml`` with Hydra overrides, outside ``@hydra.main``
    (tests, notebooks); the ``hydra`` node is dropped. Not validated: call :func:`validate`."""
    from hydra import compose as hydra_compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    GlobalHydra.instance().clear()
    with initialize_config_dir(version_base="1.3", config_dir=CONF_DIR):
        return hydra_compose(config_name=config_name, overrides=list(overrides))


def to_container(cfg: DictConfig) -> dict:
    """The resolved config as plain Python containers (what loggers receive)."""
    return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]


register_configs()

# Modules that register further env kinds when imported (their schema with register_env_schema,
# range check with register_env_validator, and, in snake_rl.training, factory, evaluator and
# offline data). Imported here, with this module, so that Hydra sees their schemas.
ENV_KIND_MODULES: List[str] = ["snake_rl.envs.dataset_kind"]


def _import_env_kinds() -> None:
    import importlib

    for name in ENV_KIND_MODULES:
        importlib.import_module(name)


_import_env_kinds()
