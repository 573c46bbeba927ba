"""Write the docs' figures from the JSON the measuring tools wrote: no figure is typed by hand.

Each `docs/data/NAME.json` holds {"renderer": MODULE, "provenance": {...}, "data": {...}}, as
written by the tool that measured it (rtctl.app.provenance.write_figure); the tool's
`render(data)` turns it into markdown. In any page under docs/ (and the README), the text
between

    <!-- figure: NAME -->
    <!-- /figure -->

is replaced by that rendering and one line saying when, at which commit, from which build, on
what host and by which command it was measured. `NAME@VIEW` renders the same data by the
tool's `render_VIEW(data)` (a short view for the README, say).

    python tools/render_docs.py            # rewrite the pages
    python tools/render_docs.py --check    # exit 1 if a page differs from its data (CI, tests)
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import re
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "docs" / "data"
BLOCK = re.compile(r"(<!-- figure: ([\w.@-]+) -->\n)(.*?)(<!-- /figure -->)", re.S)


def pages() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _module(name: str) -> ModuleType:
    """A renderer: a tool (tools/NAME.py, by its file) or a module of rtctl."""
    if name.startswith("tools/"):
        path = ROOT / name
        spec = importlib.util.spec_from_file_location(path.stem, path)
        assert spec is not None and spec.loader is not None, name
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module
    return importlib.import_module(name)


def load(name: str) -> dict[str, Any]:
    """The figure's data (a view, NAME@VIEW, is of NAME's)."""
    name = name.partition("@")[0]
    path = DATA / f"{name}.json"
    if not path.exists():
        raise SystemExit(f"render_docs: no data for figure {name!r} ({path.relative_to(ROOT)})")
    figure: dict[str, Any] = json.loads(path.read_text())
    return figure


def rendered(name: str) -> str:
    """The figure's markdown and its provenance line, as the page holds it."""
    from rtctl.app.provenance import describe

    view = name.partition("@")[2]
    figure = load(name)
    renderer = getattr(_module(figure["renderer"]), f"render_{view}" if view else "render")
    text: str = renderer(figure["data"]).rstrip()
    return f"{text}\n\n*{describe(figure['provenance'])}*\n"


def render_page(text: str) -> str:
    return BLOCK.sub(lambda m: m.group(1) + rendered(m.group(2)) + m.group(4), text)


def figures_named(text: str) -> list[str]:
    return [m.group(2) for m in BLOCK.finditer(text)]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare, do not write")
    args = parser.parse_args()
    stale = []
    for page in pages():
        text = page.read_text()
        new = render_page(text)
        if new != text:
            stale.append(page.relative_to(ROOT))
            if not args.check:
                page.write_text(new)
    if args.check and stale:
        print(f"render_docs: figures differ from their data in {', '.join(map(str, stale))}")
        return 1
    for page in stale:
        print(f"wrote {page}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
