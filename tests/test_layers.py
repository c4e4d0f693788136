"""The import layers of docs/architecture.md: every snake_rl module imports only its own layer and
the ones below it (imports inside functions included: the sources are parsed, not imported; the
modules a lazy package ``__init__`` names in its ``lazy_exports`` table count as its imports)."""

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "snake_rl"

# (prefix, layer); the longest matching prefix decides
LAYERS = [
    ("snake_rl", 0),
    ("snake_rl.errors", 0),
    ("snake_rl.checks", 0),
    ("snake_rl.dtypes", 0),
    ("snake_rl.atomic", 0),
    ("snake_rl.composition", 0),
    ("snake_rl.deploy", 0),
    ("snake_rl.options", 0),
    ("snake_rl.lazy", 0),
    ("snake_rl.dynamics", 1),
    ("snake_rl.kinematics", 1),
    ("snake_rl.trajectories", 1),
    ("snake_rl.controllers", 2),
    ("snake_rl.envs", 2),
    ("snake_rl.gym_env", 2),
    ("snake_rl.data", 3),
    ("snake_rl.agents", 3),
    ("snake_rl.evaluation", 4),
    ("snake_rl.tasks", 5),
    ("snake_rl.training", 6),
    ("snake_rl.config", 6),
    ("snake_rl.train", 7),
    ("snake_rl.cli", 7),
    ("snake_rl.report", 7),
    ("snake_rl.render", 7),
    ("snake_rl.export", 7),
    ("snake_rl.evaluation.__main__", 7),
    ("snake_rl.evaluation.offline", 7),
    ("snake_rl.data.report", 7),
    ("snake_rl.data.database_report", 7),
    ("snake_rl.data.build", 3),
    ("snake_rl.data.builder", 3),
]
# The torch-free layer: what validates a training or database-build config and builds the tools'
# argument parsers.
# These modules import (at module level) no torch, TorchRL or TensorDict and no snake_rl module
# outside this list, so a refused config or a --help starts without them (docs/benchmarks.md,
# "Start-up time of the command-line tools"; tests/test_startup.py checks the processes).
# Every package __init__ is on it (they are lazy: snake_rl.lazy).
TORCH_FREE = [
    "snake_rl",
    "snake_rl.errors",
    "snake_rl.checks",
    "snake_rl.options",
    "snake_rl.lazy",
    "snake_rl.atomic",
    "snake_rl.composition",
    "snake_rl.dynamics.params",
    "snake_rl.envs.config",
    "snake_rl.agents.spec",
    "snake_rl.tasks.spec",
    "snake_rl.config",
    "snake_rl.training.disk",
    "snake_rl.train",
    "snake_rl.cli.runs",
    "snake_rl.cli.evaluate",
    "snake_rl.evaluation.__main__",
    "snake_rl.controllers.plant_config",
    "snake_rl.trajectories.set_config",
    "snake_rl.data.sample_keys",
    "snake_rl.data.build_config",
    "snake_rl.data.build",
    "snake_rl.data.importing",
    "snake_rl.data.import",
    "snake_rl.data.residual_import",
    "snake_rl.data.residual_config",
    "snake_rl.data.build_residual",
    "snake_rl.agents.offline_config",
]
HEAVY = ("torch", "torchrl", "tensordict")

# imports forbidden although the layer order allows them (same layer)
FORBIDDEN = [
    ("snake_rl.controllers", "snake_rl.envs"),
    ("snake_rl.controllers", "snake_rl.gym_env"),
    ("snake_rl.agents", "snake_rl.data"),
    # the database knows no evaluation (its report's error statistics: snake_rl.trajectories.tracking_errors)
    ("snake_rl.data", "snake_rl.evaluation"),
    # the loop reaches evaluation only through the task (Task.evaluate, Task.greedy_episodes)
    ("snake_rl.training", "snake_rl.evaluation"),
]


def layer(module: str) -> int:
    best = max((p for p, _ in LAYERS if module == p or module.startswith(p + ".")), key=len)
    return dict(LAYERS)[best]


def module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports(path: Path) -> list[tuple[str, int]]:
    """``(imported snake_rl module, line)`` for every import statement of a file and every module of a
    ``lazy_exports(__name__, {module: [names]})`` table (:mod:`snake_rl.lazy`)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "lazy_exports":
            table = node.args[1]
            assert isinstance(table, ast.Dict), f"{path}: lazy_exports needs a literal table"
            for key in table.keys:
                assert isinstance(key, ast.Constant) and isinstance(key.value, str), f"{path}: module names as strings"
                out.append((key.value, key.lineno))
        elif isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names if a.name.startswith("snake_rl")]
        elif (
            isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("snake_rl") and node.level == 0
        ):
            for a in node.names:  # "from snake_rl.x import y": y may be a module of its own
                sub = f"{node.module}.{a.name}"
                target = sub if (PKG.parent / Path(*sub.split("."))).with_suffix(".py").exists() else node.module
                out.append((target, node.lineno))
    return out


FILES = sorted(PKG.rglob("*.py"))


@pytest.mark.parametrize("path", FILES, ids=[module_name(p) for p in FILES])
def test_imports_follow_the_layers(path):
    me = module_name(path)
    bad = []
    for target, line in imports(path):
        if layer(target) > layer(me):
            bad.append(f"line {line}: {target} (layer {layer(target)}) from layer {layer(me)}")
        for a, b in FORBIDDEN:
            if (me == a or me.startswith(a + ".")) and (target == b or target.startswith(b + ".")):
                bad.append(f"line {line}: {target} (never from {a})")
    assert not bad, f"{me} imports above its layer:\n" + "\n".join(bad)


def test_the_table_names_every_package():
    top = {p.name.removesuffix(".py") for p in PKG.iterdir() if p.suffix == ".py" or (p / "__init__.py").exists()}
    named = {p.split(".")[1] for p, _ in LAYERS if "." in p}
    assert top - {"__init__", "__main__"} <= named, sorted(top - named)


def module_level_imports(path: Path) -> list[tuple[str, int]]:
    """``(module, line)`` of the imports a module runs when it is imported: its top-level statements
    (and the bodies of top-level ``if`` / ``try``), not functions or ``if TYPE_CHECKING:`` blocks."""
    out = []

    def visit(body):
        for node in body:
            if isinstance(node, ast.Import):
                out.extend((a.name, node.lineno) for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                for a in node.names:
                    sub = f"{node.module}.{a.name}"
                    is_module = (PKG.parent / Path(*sub.split("."))).with_suffix(".py").exists()
                    out.append((sub if is_module else node.module, node.lineno))
            elif isinstance(node, ast.If) and "TYPE_CHECKING" not in ast.unparse(node.test):
                visit(node.body)
                visit(node.orelse)
            elif isinstance(node, ast.Try):
                visit(node.body)

    visit(ast.parse(path.read_text()).body)
    for node in ast.walk(ast.parse(path.read_text())):  # a lazy package's table is imported at first use only
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "lazy_exports":
            out = [(m, line) for m, line in out if m != "snake_rl.lazy"] + [("snake_rl.lazy", node.lineno)]
    return out


def _torch_free(module: str) -> bool:
    return module in TORCH_FREE or (PKG.parent / Path(*module.split(".")) / "__init__.py").exists()


PACKAGES = sorted(p.parent for p in PKG.rglob("__init__.py"))
TORCH_FREE_FILES = [PKG.parent / Path(*m.split(".")) for m in TORCH_FREE]
TORCH_FREE_FILES = [p / "__init__.py" if p.is_dir() else p.with_suffix(".py") for p in TORCH_FREE_FILES]


@pytest.mark.parametrize(
    "path", TORCH_FREE_FILES + [p / "__init__.py" for p in PACKAGES], ids=lambda p: module_name(p) or "snake_rl"
)
def test_the_torch_free_layer_imports_no_torch(path):
    me = module_name(path)
    bad = []
    for target, line in module_level_imports(path):
        if target.split(".")[0] in HEAVY:
            bad.append(f"line {line}: {target}")
        elif target.startswith("snake_rl") and not _torch_free(target):
            bad.append(f"line {line}: {target} (not in TORCH_FREE)")
    assert not bad, f"{me} is torch-free (TORCH_FREE, or a package __init__) but imports:\n" + "\n".join(bad)
