"""Hydra configs of snake_rl (a package so tests can use ``initialize_config_module("conf")``)."""
