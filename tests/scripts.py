"""Load a file of ``scripts/`` as a module (the scripts are not a package), for the tests of them."""

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def load_script(name: str) -> ModuleType:
    """``scripts/<name>.py`` (``name`` may hold a folder: ``diagnostics/model_based_floor``) executed as
    a fresh module named after the file (registered in ``sys.modules`` first, as an import does:
    dataclasses look their module up there)."""
    path = SCRIPTS / f"{name}.py"
    name = path.stem
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod
