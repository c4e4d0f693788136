"""Snake manipulator dynamics: parameters, kinematics, Lagrangian dynamics, integrators.

The names are imported from their modules at first use (:mod:`snake_rl.lazy`)."""

from snake_rl.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "snake_rl.dynamics.params": ["SnakeParams", "INTEGRATORS", "KINEMATICS"],
        "snake_rl.dynamics.model": ["SnakeDynamics"],
        "snake_rl.dynamics.angles": ["wrap_angle"],
    },
)
