"""The layering the architecture asks for, over every file of every package, recursively:

- exactly one module of rtctl, the composition root `rtctl/app/backends.py`, names `drivers` or
  `sim`, whether by an import statement (at module level or inside a function), by a string
  handed to `importlib.import_module` / `__import__`, or by an entry-point string
  ("package.module:attr");
- `drivers` never names `sim`, and `sim` never names `drivers`;
- only the application (`rtctl.app`, and `rtctl/__main__.py` which calls it) names `rtctl.app`;
- inside rtctl the packages stand in one order, each naming only those below it (ORDER), the
  control core names no protocol (it speaks the HAL's language), and no module names, however
  late, a module that names it back.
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


def _module_name(path: Path, root: Path = ROOT) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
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


# Inside rtctl, lowest first: a package names only itself and those before it.
ORDER = (
    "errors",
    "native",
    "config",
    "friction",
    "protocol",
    "telemetry",
    "core",
    "offline",
    "app",
)
# The package's face (version, the lazy rtctl.read_run, `python -m rtctl`) stands above all.
FACES = {ROOT / "rtctl" / "__init__.py", ROOT / "rtctl" / "__main__.py"}
# What the control core may never name: it knows a drive only through the HAL.
CORE_NEVER = ("rtctl.protocol",)


def _rtctl_package(name: str) -> str | None:
    parts = name.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == "rtctl" else None


def order_violations(paths: list[Path], root: Path = ROOT) -> list[str]:
    rank = {name: i for i, name in enumerate(ORDER)}
    found = []
    for path in paths:
        if path in FACES:
            continue
        module = _module_name(path, root)
        own = _rtctl_package(module)
        assert own in rank, f"{path.relative_to(root)}: a package not in ORDER"
        names = named_modules(path, module)
        above = sorted(
            {p for n in names if (p := _rtctl_package(n)) in rank and rank[p] > rank[own]}
        )
        found += [f"{path.relative_to(root)} ({own}) names rtctl.{p}, above it" for p in above]
        if own == "core" and any(n.startswith(CORE_NEVER) for n in names):
            found.append(f"{path.relative_to(root)} (core) names {', '.join(CORE_NEVER)}")
    return found


def circles(paths: list[Path], root: Path = ROOT) -> list[list[str]]:
    """Groups of modules that name each other round, at module level or late."""
    modules = {_module_name(p, root): p for p in paths}
    graph: dict[str, set[str]] = {}
    for module, path in modules.items():
        deps = set()
        for name in named_modules(path, module):
            parts = name.split(".")
            for i in range(len(parts), 0, -1):
                candidate = ".".join(parts[:i])
                if candidate in modules:
                    if candidate != module and candidate != "rtctl":
                        deps.add(candidate)
                    break
        graph[module] = deps
    found = []
    seen: set[str] = set()
    for start in sorted(graph):
        if start in seen:
            continue
        # Every module `start` reaches; those that also reach `start` share its circle.
        reach, todo = set(), [start]
        while todo:
            for dep in graph[todo.pop()]:
                if dep not in reach:
                    reach.add(dep)
                    todo.append(dep)
        ring = sorted(m for m in reach if m == start or start in _reached(graph, m))
        if len(ring) > 1:
            found.append(ring)
            seen.update(ring)
    return found


def _reached(graph: dict[str, set[str]], start: str) -> set[str]:
    reach, todo = set(), [start]
    while todo:
        for dep in graph[todo.pop()]:
            if dep not in reach:
                reach.add(dep)
                todo.append(dep)
    return reach


def test_the_layers_hold() -> None:
    assert violations() == []


def test_the_packages_inside_rtctl_stand_in_order() -> None:
    assert order_violations(sources("rtctl")) == []


def test_no_module_of_rtctl_names_itself_round_a_circle() -> None:
    assert circles(sources("rtctl")) == []


def test_a_package_that_names_one_above_it_is_caught(tmp_path: Path) -> None:
    """The order test on a copy of a real module with one deliberate violation: the config
    naming the telemetry, and the core naming a protocol constant."""
    package = tmp_path / "rtctl"
    (package / "config").mkdir(parents=True)
    (package / "core").mkdir()
    config_module = package / "config" / "probe.py"
    config_module.write_text("from rtctl.telemetry.topics import CYCLE_RECORD\n")
    core_module = package / "core" / "probe.py"
    core_module.write_text("def late():\n    from rtctl.protocol.codec import AMP_ENABLED\n")
    found = order_violations([config_module, core_module], tmp_path)
    assert found == [
        "rtctl/config/probe.py (config) names rtctl.telemetry, above it",
        "rtctl/core/probe.py (core) names rtctl.protocol",
    ]


def test_a_circle_is_caught(tmp_path: Path) -> None:
    package = tmp_path / "rtctl" / "config"
    package.mkdir(parents=True)
    (package / "a.py").write_text("from rtctl.config import b\n")
    (package / "b.py").write_text("def late():\n    import rtctl.config.a\n")
    assert circles(sorted(package.glob("*.py")), tmp_path) == [["rtctl.config.a", "rtctl.config.b"]]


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
