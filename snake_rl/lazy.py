"""Lazy package attributes (PEP 562): a package's public names, imported from their modules at first use.

A package ``__init__`` that only re-exports names of its modules lists them instead of importing them::

    __getattr__, __dir__, __all__ = lazy_exports(__name__, {"snake_rl.envs.snake_env": ["SnakeEnv"], ...})

``import snake_rl.envs`` then imports none of its modules (nor torch), and ``from snake_rl.envs import
SnakeEnv`` or ``snake_rl.envs.SnakeEnv`` imports ``snake_rl.envs.snake_env`` at that moment. A module of
the package is an attribute too (``snake_rl.training.checkpoint`` imports it when first read), so a
tool can hold ``import snake_rl.training as training`` at the top and pay for the training stack only
once a run starts (``docs/benchmarks.md``, "Start-up time of the command-line tools").
``tests/test_layers.py`` reads the tables' module names as imports of the package.
"""

from __future__ import annotations

import importlib
import sys
from typing import Callable, Mapping, Sequence


def lazy_exports(
    package: str, exports: Mapping[str, Sequence[str]]
) -> tuple[Callable[[str], object], Callable[[], list[str]], list[str]]:
    """``(__getattr__, __dir__, __all__)`` of ``package`` whose public names are ``exports``
    (``{module: [names]}``, each module a full name below ``package``)."""
    where: dict[str, str] = {}
    for module, names in exports.items():
        if not module.startswith(package + "."):
            raise ValueError(f"{package}: {module} is not a module of the package")
        for name in names:
            if name in where:
                raise ValueError(f"{package}: {name} is exported by {where[name]} and {module}")
            where[name] = module

    def __getattr__(name: str) -> object:
        if name.startswith("__"):
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        module = where.get(name)
        if module is not None:
            value = getattr(importlib.import_module(module), name)
        else:  # a module of the package, imported when first read as an attribute
            try:
                value = importlib.import_module(f"{package}.{name}")
            except ModuleNotFoundError as exc:
                if exc.name != f"{package}.{name}":
                    raise
                raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        setattr(sys.modules[package], name, value)  # the next access is a plain attribute
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(where))

    return __getattr__, __dir__, list(where)
