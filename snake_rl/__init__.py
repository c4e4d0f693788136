"""snake_rl: learning controllers for snake (hyper-redundant) manipulators."""

__version__ = "0.1.0"
