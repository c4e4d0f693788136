"""Snake manipulator dynamics: parameters, kinematics, Lagrangian dynamics, integrators."""

from snake_rl.dynamics.angles import wrap_angle
from snake_rl.dynamics.model import INTEGRATORS, SnakeDynamics
from snake_rl.dynamics.params import KINEMATICS, SnakeParams

__all__ = ["SnakeParams", "SnakeDynamics", "INTEGRATORS", "KINEMATICS", "wrap_angle"]
