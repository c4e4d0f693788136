"""The errors a user can cause and fix: each names the field or file, what was wrong and what is allowed.

Command-line tools print them as one line and exit 2 (no traceback); every other exception is a bug
and keeps its traceback. Plain Python: importable from every layer.
"""

from __future__ import annotations


class UserError(ValueError):
    """Base of the expected errors (bad config, bad file, bad state)."""


class ConfigError(UserError):
    """A config value out of its allowed range; the message names the field."""


__all__ = ["UserError", "ConfigError"]
