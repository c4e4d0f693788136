"""Entry point: ``python -m snake_rl.train [overrides]`` (Hydra, configs in ``conf/``).

Without overrides it runs the README's main job, a short model-based training of the 2-link arm.
Examples::

    python -m snake_rl.train +experiment=model_based seed=3 logger=wandb
    python -m snake_rl.train -m hydra/launcher=joblib seed=0,1,2
    python -m snake_rl.train hydra.run.dir=outputs/default/2026-01-01/10-00-00 resume=true

See ``docs/training.md`` for the config groups, outputs and resume rules.
"""

from __future__ import annotations

import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

import snake_rl.config  # noqa: F401  (registers the structured-config schema)
from snake_rl.config import ConfigError, validate


@hydra.main(version_base="1.3", config_path="../conf", config_name="config")
def main(cfg: DictConfig) -> float:
    try:
        validate(cfg)  # ranges first, before any work
    except ConfigError as err:  # a user's mistake: the message, not a traceback
        print(f"snake_rl.train: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    from snake_rl.training import train

    summary = train(cfg, HydraConfig.get().runtime.output_dir)
    return summary["final_average_reward"]


if __name__ == "__main__":
    main()
