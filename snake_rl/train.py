"""Entry point: ``python -m snake_rl.train [overrides]`` (Hydra; configs in ``conf/``).

A bare run trains the groups' defaults (a model-based DDPG run of 200 episodes on 16 envs); the
README's main job is ``python -m snake_rl.train preset=main_job``. Examples::

    python -m snake_rl.train +experiment=model_based seed=3 logger=wandb
    python -m snake_rl.train -m seed=0,1,2
    python -m snake_rl.train hydra.run.dir=outputs/default/2026-01-01/10-00-00 resume=true

See ``docs/training.md`` for the config groups, outputs and resume rules.
"""

from __future__ import annotations

import sys

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

import snake_rl.training as training
from snake_rl.composition import check_composes
from snake_rl.config import CONF_MODULE, register_configs, validate
from snake_rl.errors import UserError, debug_requested, report_and_exit
from snake_rl.training.disk import disk_full_error


@hydra.main(version_base="1.3", config_path="pkg://snake_rl.conf", config_name="config")
def _run(cfg: DictConfig) -> float:
    run_dir = HydraConfig.get().runtime.output_dir
    try:
        validate(cfg)  # ranges first, before any work
        summary = training.train(cfg, run_dir)
    except Exception as exc:  # a user's mistake (config, database, checkpoint) or a full disk: one line
        err = exc if isinstance(exc, UserError) else disk_full_error(exc, run_dir)
        if err is None or debug_requested():
            raise
        report_and_exit("snake_rl.train", err)
    return summary["final_average_reward"]


def main() -> None:
    """``python -m snake_rl.train`` / ``snake-rl-train``: register the config schema, refuse a config
    that does not compose (one line, exit 2), then run Hydra."""
    register_configs()
    check_composes("snake_rl.train", CONF_MODULE, "config", sys.argv[1:])
    _run()


if __name__ == "__main__":
    main()
