"""The import layers of docs/architecture.md: every snake_rl module imports only its own layer and
the ones below it (imports inside functions included: the sources are parsed, not imported)."""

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
    ("snake_rl.data.report", 7),
    ("snake_rl.data.database_report", 7),
    ("snake_rl.data.build", 3),
]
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
    """``(imported snake_rl module, line)`` for every import statement of a file."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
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
