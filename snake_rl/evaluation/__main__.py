"""``python -m snake_rl.evaluation RUN_DIR``: the closed-loop evaluation tool (:mod:`snake_rl.cli.evaluate`)."""

from snake_rl.cli.evaluate import load_actor, main

__all__ = ["main", "load_actor"]

if __name__ == "__main__":
    main()
