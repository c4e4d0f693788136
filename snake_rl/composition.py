"""Composition errors of a Hydra entry point as one line and exit status 2.

Hydra composes the config before the task function runs and reports a composition error (an
unknown key, an unknown group option, a wrong type) itself, with exit status 1. The entry points
call :func:`check_composes` first: it composes the same config with Hydra's Compose API and turns a
composition error into the tools' expected-error path (:mod:`snake_rl.errors`). Command lines it
cannot check in one composition (sweeps, Hydra's own flags such as ``-m`` or ``--config-dir``) are
left to Hydra.
"""

from __future__ import annotations

from typing import Optional, Sequence

from hydra import compose, initialize_config_module
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import HydraException
from omegaconf.errors import OmegaConfBaseException

from snake_rl.errors import debug_requested, report_and_exit


def single_run_overrides(argv: Sequence[str]) -> Optional[list[str]]:
    """The overrides of a command line that one composition checks, or None (a Hydra flag or a sweep)."""
    if any(a.startswith("-") for a in argv):
        return None
    try:
        parsed = OverridesParser.create().parse_overrides(list(argv))
    except HydraException:
        return None  # Hydra reports the syntax error itself
    return None if any(o.is_sweep_override() for o in parsed) else list(argv)


def check_composes(prog: str, config_module: str, config_name: str, argv: Sequence[str]) -> None:
    """Compose ``config_name`` of ``config_module`` with the command line's overrides; on a
    composition error print its first lines as ``prog: ...`` and exit 2 (traceback with
    ``HYDRA_FULL_ERROR=1``)."""
    overrides = single_run_overrides(argv)
    if overrides is None:
        return
    GlobalHydra.instance().clear()
    try:
        with initialize_config_module(version_base="1.3", config_module=config_module):
            compose(config_name=config_name, overrides=overrides)
    except (HydraException, OmegaConfBaseException) as err:
        if debug_requested():
            raise
        lines = [line.strip() for line in str(err).splitlines() if line.strip()]
        report_and_exit(prog, " ".join(lines[:3]))
    finally:
        GlobalHydra.instance().clear()
