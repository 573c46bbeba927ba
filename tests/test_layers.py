"""The layering the architecture asks for: drivers and sim never import each other, and rtctl
imports them only on demand (inside a function), never at module level."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def imports(path: Path, top_level_only: bool) -> set[str]:
    tree = ast.parse(path.read_text())
    nodes = tree.body if top_level_only else list(ast.walk(tree))
    names: set[str] = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize(
    ("package", "forbidden", "top_level_only"),
    [
        ("drivers", {"sim"}, False),
        ("sim", {"drivers"}, False),
        ("rtctl", {"sim", "drivers"}, True),
    ],
)
def test_layers(package: str, forbidden: set[str], top_level_only: bool) -> None:
    for path in sorted((ROOT / package).glob("*.py")):
        bad = imports(path, top_level_only) & forbidden
        assert not bad, f"{path.relative_to(ROOT)} imports {bad}"
