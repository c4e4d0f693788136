"""``python -m snake_rl.data.report DATABASE``: a database's figures and PID errors (:mod:`snake_rl.data.database_report`)."""

from snake_rl.data.database_report import main

if __name__ == "__main__":
    main()
