"""The errors a user can cause and fix, and the one way every command-line tool reports them.

An expected error (a :class:`UserError`: bad config, bad file, bad state) names the field or file,
what was wrong and what is allowed; a tool prints it as one line and exits 2, without a traceback
unless ``--debug`` (argparse tools) or ``HYDRA_FULL_ERROR=1`` asks for one. Every other exception is
a bug and keeps its traceback. Plain Python: importable from every layer.
"""

from __future__ import annotations

import functools
import os
import sys
from typing import Callable, Optional, Sequence

#: Exit status of a command refused for an expected error.
EXIT_USER_ERROR = 2
DEBUG_FLAG = "--debug"


class UserError(ValueError):
    """Base of the expected errors (bad config, bad file, bad state)."""


class ConfigError(UserError):
    """A config value out of its allowed range; the message names the field."""


def debug_requested(argv: Sequence[str] = ()) -> bool:
    """Whether a traceback was asked for (``--debug`` in ``argv``, or ``HYDRA_FULL_ERROR=1``)."""
    return DEBUG_FLAG in argv or os.environ.get("HYDRA_FULL_ERROR") == "1"


def report_and_exit(prog: str, err: BaseException) -> None:
    """Print ``prog: message`` to stderr and exit with :data:`EXIT_USER_ERROR`."""
    print(f"{prog}: {err}", file=sys.stderr)
    raise SystemExit(EXIT_USER_ERROR) from None


def cli(prog: str) -> Callable:
    """Decorate a tool's ``main(argv=None)``: a :class:`UserError` becomes one line on stderr and exit
    status 2 (the traceback with ``--debug`` or ``HYDRA_FULL_ERROR=1``); ``--debug`` is taken out of
    ``argv`` before ``main`` sees it."""

    def wrap(main: Callable) -> Callable:
        @functools.wraps(main)
        def run(argv: Optional[Sequence[str]] = None):
            args = list(sys.argv[1:] if argv is None else argv)
            debug = debug_requested(args)
            try:
                return main([a for a in args if a != DEBUG_FLAG])
            except UserError as err:
                if debug:
                    raise
                report_and_exit(prog, err)

        return run

    return wrap


__all__ = ["UserError", "ConfigError", "EXIT_USER_ERROR", "cli", "debug_requested", "report_and_exit"]
