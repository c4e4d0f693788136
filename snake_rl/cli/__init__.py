"""The command-line tools (the top layer): each a ``main(argv=None)``, run by ``python -m snake_rl.<name>``
and by the console scripts of ``pyproject.toml``."""
