"""Range checks of config fields, raising :class:`~snake_rl.errors.ConfigError` with the field's
full name, the allowed range and the value. Plain Python: importable from every layer."""

from __future__ import annotations

import math
from typing import Any

from snake_rl.errors import ConfigError


def need(ok: bool, name: str, allowed: str, value: Any) -> None:
    """Raise ``ConfigError("config field NAME must be ALLOWED, got VALUE")`` unless ``ok``."""
    if not ok:
        raise ConfigError(f"config field {name} must be {allowed}, got {value!r}")


def is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def pos_int(cfg: Any, prefix: str, key: str, minimum: int = 1) -> None:
    v = cfg[key]
    need(is_int(v) and v >= minimum, f"{prefix}.{key}", f"an integer >= {minimum}", v)


def float_range(
    cfg: Any, prefix: str, key: str, lo: float, hi: float, *, lo_open: bool = False, hi_open: bool = False
) -> None:
    v = cfg[key]
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    ok = ok and (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    interval = f"{'(' if lo_open else '['}{lo}, {hi}{')' if hi_open else ']'}"
    need(ok, f"{prefix}.{key}", f"a finite number in {interval}", v)


def choice(cfg: Any, prefix: str, key: str, choices: tuple) -> None:
    need(cfg[key] in choices, f"{prefix}.{key}", f"one of {choices}", cfg[key])


def layers(cfg: Any, prefix: str, key: str, allow_empty: bool) -> None:
    v = list(cfg[key])
    ok = (allow_empty or len(v) > 0) and all(is_int(x) and x >= 1 for x in v)
    need(ok, f"{prefix}.{key}", "a list of integers >= 1" + ("" if allow_empty else " (non-empty)"), v)
