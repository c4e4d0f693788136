"""Training: the loop, its envs, logging, checkpoints and figures.

The names are imported from their modules at first use (:mod:`snake_rl.lazy`)."""

from snake_rl.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "snake_rl.training.envs": ["make_base_env", "make_env"],
        "snake_rl.training.loop": ["Trainer", "train"],
    },
)
