"""Float dtypes by config name (``float32`` | ``float64``): the one map every config uses."""

from __future__ import annotations

import torch

from snake_rl.options import FLOAT_DTYPE_NAMES

FLOAT_DTYPES = {name: getattr(torch, name) for name in FLOAT_DTYPE_NAMES}


def float_dtype(name: str) -> torch.dtype:
    """The torch dtype of a config name; ``ValueError`` naming the allowed ones otherwise."""
    try:
        return FLOAT_DTYPES[str(name)]
    except KeyError:
        raise ValueError(f"dtype must be one of {tuple(FLOAT_DTYPES)}, got {name!r}") from None
