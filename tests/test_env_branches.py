"""Per-kind differences live on the env specs (anl_ti/envs/): no module outside anl_ti/envs/ and the
registries branches on an env kind's name, and the layers import downward.

A branch is a comparison with a kind's name (`env == "maze3d"`, `env != "office"`), a membership
test in a literal of names (`env in ("maze3d", "office")`) or a dict keyed by names
(every key a kind's name, `{"maze2d": ...}`); naming a kind to use it (`env_spec("maze3d")`, `ENV = "office"`, a
click.Choice) is not. Each is found in the source's syntax tree, so comments and docstrings do not count."""
import ast
from pathlib import Path

import pytest

from anl_ti.envs.registry import ENV_NAMES

ROOT = Path(__file__).resolve().parents[1]
ALLOWED = ("anl_ti/envs/",)  # the specs themselves
REGISTRIES = ("anl_ti/envs/registry.py", "anl_ti/methods/registry.py", "anl_ti/perception/registry.py")


def sources() -> list[Path]:
    files = [ROOT / "cli.py", *sorted((ROOT / "anl_ti").rglob("*.py"))]
    return [path for path in files
            if not str(path.relative_to(ROOT)).startswith(ALLOWED) and str(path.relative_to(ROOT)) not in REGISTRIES]


def _names(node: ast.AST) -> list[str]:
    """The env names a constant, or a tuple, list or set of constants, holds."""
    items = node.elts if isinstance(node, (ast.Tuple, ast.List, ast.Set)) else [node]
    return [item.value for item in items if isinstance(item, ast.Constant) and item.value in ENV_NAMES]


def branches(tree: ast.AST) -> list[tuple[int, str]]:
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare):
            for op, left, right in zip(node.ops, [node.left, *node.comparators], node.comparators):
                if isinstance(op, (ast.Eq, ast.NotEq)) and (_names(left) + _names(right)):
                    found.append((node.lineno, ast.unparse(node)))
                elif isinstance(op, (ast.In, ast.NotIn)) and _names(right):
                    found.append((node.lineno, ast.unparse(node)))
        elif isinstance(node, ast.Dict) and node.keys and all(key is not None and _names(key) for key in node.keys):
            found.append((node.lineno, ast.unparse(node)[:80]))  # a dict by kind (not one that has an "office" room)
    return found


def test_the_detector_finds_the_branches_it_is_meant_to():
    code = ('a = env == "maze3d"\nb = env in ("maze3d", "office")\nc = {"maze2d": 1}\n'
            'd = "office" in result\ne = env_spec("maze3d")\nENV = "office"\nf = {"office": 1, "meeting": 2}')
    assert [line for line, _ in branches(ast.parse(code))] == [1, 2, 3]


@pytest.mark.parametrize("path", sources(), ids=lambda path: str(path.relative_to(ROOT)))
def test_no_module_outside_the_envs_branches_on_an_env_name(path):
    found = branches(ast.parse(path.read_text(), str(path)))
    assert not found, f"{path.relative_to(ROOT)}: " + "; ".join(f"line {line}: {text}" for line, text in found)


# Each layer and the packages it may not import (the data flows one way: docs/architecture.md).
LAYERS = {
    "anl_ti/models": ("anl_ti.envs", "anl_ti.train", "anl_ti.evaluate", "anl_ti.methods"),
    "anl_ti/envs": ("anl_ti.train", "anl_ti.evaluate", "anl_ti.methods", "anl_ti.gym", "anl_ti.table"),
    "anl_ti/world": ("anl_ti.envs", "anl_ti.train", "anl_ti.evaluate"),
    "anl_ti/gym.py": ("anl_ti.train",),
}


def _imports(tree: ast.AST) -> list[str]:
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.append(node.module)
    return names


@pytest.mark.parametrize("layer", LAYERS)
def test_the_layers_import_downward(layer):
    where = ROOT / layer
    files = [where] if where.is_file() else sorted(where.rglob("*.py"))
    upward = [f"{path.relative_to(ROOT)} imports {name}" for path in files
              for name in _imports(ast.parse(path.read_text())) if name.startswith(LAYERS[layer])]
    assert not upward, "; ".join(upward)
