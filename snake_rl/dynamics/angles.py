"""Angle helpers shared by the envs and the controllers."""

from __future__ import annotations

import torch


def wrap_angle(x: torch.Tensor) -> torch.Tensor:
    """``x`` wrapped to (-pi, pi] (elementwise)."""
    return torch.pi - torch.remainder(torch.pi - x, 2 * torch.pi)
