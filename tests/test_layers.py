"""The layering the architecture asks for, over every file of every package, recursively:

- exactly one module of rtctl, the composition root `rtctl/app/backends.py`, names `drivers` or
  `sim`, whether by an import statement (at module level or inside a function), by a string
  handed to `importlib.import_module` / `__import__`, or by an entry-point string
  ("package.module:attr");
- `drivers` never names `sim`, and `sim` never names `drivers`;
- only the application (`rtctl.app`, and `rtctl/__main__.py` which calls it) names `rtctl.app`.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
COMPOSITION_ROOT = ROOT / "rtctl" / "app" / "backends.py"
_ENTRY_POINT = re.compile(r"^([A-Za-z_][\w]*(?:\.[A-Za-z_]\w*)*):[A-Za-z_]\w*$")
_IMPORTERS = {"import_module", "__import__"}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def named_modules(path: Path, module: str | None = None) -> set[str]:
    """Every module the file names: imports anywhere in it (relative ones resolved), strings
    given to import_module or __import__, and entry-point strings."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = (module or _module_name(path)).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                source = ".".join([*base, node.module] if node.module else base)
            else:
                source = node.module or ""
            names.add(source)
            names.update(f"{source}.{alias.name}" for alias in node.names)
        elif isinstance(node, ast.Call):
            func = node.func
            called = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            first = node.args[0] if node.args else None
            if called in _IMPORTERS and isinstance(first, ast.Constant):
                names.add(str(first.value))
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            match = _ENTRY_POINT.match(node.value)
            if match:
                names.add(match.group(1))
    return names


def tops(names: set[str]) -> set[str]:
    return {n.split(".")[0] for n in names}


def sources(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def violations() -> list[str]:
    found = []
    for path in sources("rtctl"):
        bad = tops(named_modules(path)) & {"drivers", "sim"}
        if bad and path != COMPOSITION_ROOT:
            found.append(f"{path.relative_to(ROOT)} names {sorted(bad)}")
    for package, other in (("drivers", "sim"), ("sim", "drivers")):
        for path in sources(package):
            if other in tops(named_modules(path)):
                found.append(f"{path.relative_to(ROOT)} names {other}")
    for package in ("rtctl", "drivers", "sim"):
        for path in sources(package):
            inside_app = path.is_relative_to(ROOT / "rtctl" / "app")
            if inside_app or path == ROOT / "rtctl" / "__main__.py":
                continue
            if any(n == "rtctl.app" or n.startswith("rtctl.app.") for n in named_modules(path)):
                found.append(f"{path.relative_to(ROOT)} names rtctl.app")
    return found


def test_the_layers_hold() -> None:
    assert violations() == []


def test_the_composition_root_names_both_backend_packages() -> None:
    """The rule above would hold vacuously if the walk saw nothing."""
    assert {"drivers", "sim"} <= tops(named_modules(COMPOSITION_ROOT))
    assert len(sources("rtctl")) > 30  # every subpackage is walked, not only the top folder


@pytest.mark.parametrize(
    "snippet",
    [
        "import sim.plant\n",
        "from sim import plant\n",
        "def late():\n    from drivers.can_servo import CanServoDriver\n",
        "import importlib\nimportlib.import_module('drivers.backend')\n",
        "from importlib import import_module\nimport_module('sim.device')\n",
        "__import__('sim')\n",
        "TARGET = 'drivers.backend:open_can_backend'\n",
    ],
)
def test_each_way_of_naming_a_backend_is_caught(tmp_path: Path, snippet: str) -> None:
    module = tmp_path / "probe.py"
    module.write_text(snippet)
    assert tops(named_modules(module, "probe")) & {"drivers", "sim"}


def test_config_keys_are_not_mistaken_for_modules(tmp_path: Path) -> None:
    module = tmp_path / "probe.py"
    module.write_text("OVERRIDES = ['sim.faults.seed=7', 'sim.wire']\n")
    assert not tops(named_modules(module, "probe")) & {"drivers", "sim"}
