"""``python -m snake_rl.report PATH``: the paper's Tables 2 and 3 from training runs (:mod:`snake_rl.cli.paper_tables`)."""

from snake_rl.cli.paper_tables import main

if __name__ == "__main__":
    main()
