"""The README and the docs are held to the code: every figure is what its data renders (no
figure typed by hand), every command line shown parses with the real argument parser (a
tool's flags are flags of that tool), every config key named exists in the schema, and every
relative link, anchor included, resolves."""

from __future__ import annotations

import dataclasses
import re
import shlex
import subprocess
import sys
import typing
from functools import cache
from pathlib import Path

import pytest

from rtctl.app.cli import build_parser
from rtctl.config import RunConfig

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))
import render_docs  # noqa: E402  (a tool, found beside the tests' root)

PAGES = [ROOT / "README.md", ROOT / "CHANGELOG.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"```[a-z]*\n(.*?)```", re.S)
INDENTED = re.compile(r"(?:^|\n\n)((?:    .*\n?)+)")
INLINE = re.compile(r"`([^`\n]+)`")
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
KEY = re.compile(r"^[a-z][a-z0-9_]*(?:\.[a-z0-9_]+)+$")


def _page_id(path: Path) -> str:
    return str(path.relative_to(ROOT))


def _refused_examples(lines: list[str]) -> list[str]:
    """A block's lines less the examples of refusal: a command the next line of which is
    rtctl's one-line error, and that error (they show a mistake on purpose)."""
    kept: list[str] = []
    skip_next = False
    for this, following in zip(lines, [*lines[1:], ""], strict=True):
        if skip_next:
            skip_next = False
            continue
        if following.strip().startswith("rtctl: ") and "rtctl " in this:
            skip_next = True
            continue
        kept.append(this)
    return kept


def code_lines(text: str, inline: bool = True) -> list[str]:
    """Every line of fenced and indented code blocks, and (`inline`) every inline code span;
    figures and examples of refusal left out."""
    without_figures = render_docs.BLOCK.sub("", text)  # figures are the data's: checked apart
    lines: list[str] = []
    for block in FENCE.findall(without_figures):
        lines += _refused_examples(block.splitlines())
    rest = FENCE.sub("", without_figures)
    for block in INDENTED.findall(rest):
        lines += _refused_examples([line[4:] for line in block.splitlines()])
    if inline:
        lines += INLINE.findall(rest)
    return [line.strip() for line in lines if line.strip()]


def commands(text: str, program: str, inline: bool = False) -> list[str]:
    """Command lines of `program` (`rtctl`, or `python tools/X.py`) as shown, prompt and
    comments stripped: those of code blocks, or (`inline`) those named in running text."""
    found = []
    spans = set(code_lines(text, inline=False))
    for line in code_lines(text, inline=inline):
        if inline and line in spans:
            continue
        line = line.removeprefix("$ ").split("  #")[0].strip()
        line = re.sub(r"^\.venv/bin/", "", line)
        if re.match(rf"{re.escape(program)}( [a-z][\w-]*(\.py)?\b|$)", line):
            found.append(line)
    return found


def is_synopsis(line: str) -> bool:
    return any(mark in line for mark in ("[", "...", "|", "<", "KEY=V", "FILE", "RUN.mcap"))


def subparsers() -> dict[str, object]:
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return dict(action.choices)  # type: ignore[arg-type]


def check_rtctl_line(line: str, mention: bool = False) -> str | None:
    """Why `line` (an rtctl command line as the docs show it) is wrong, or None. A synopsis,
    or a `mention` in running text, names a subcommand and flags that must exist; a command
    line must parse whole."""
    words = shlex.split(line)[1:]
    if not words:
        return None
    parsers = subparsers()
    if words[0] not in parsers:
        return f"no subcommand {words[0]!r}"
    if mention or is_synopsis(line):
        known = {o for a in parsers[words[0]]._actions for o in a.option_strings}  # type: ignore[attr-defined]
        unknown = [w for w in re.findall(r"--[a-z][a-z-]*", line) if w not in known]
        return f"{words[0]} has no {', '.join(unknown)}" if unknown else None
    try:
        build_parser().parse_args(words)
    except SystemExit:
        return "the parser refuses it"
    return None


@cache
def tool_help(tool: str) -> str:
    done = subprocess.run(
        [sys.executable, str(ROOT / tool), "--help"], capture_output=True, text=True, timeout=120
    )
    return done.stdout


def check_tool_line(line: str) -> str | None:
    tool = line.split()[1]
    if not (ROOT / tool).exists():
        return f"no {tool}"
    unknown = [w for w in re.findall(r"--[a-z][a-z-]*", line) if w not in tool_help(tool)]
    return f"{tool} has no {', '.join(unknown)}" if unknown else None


def schema_has(key: str) -> bool:
    node: object = RunConfig
    for part in key.split("."):
        if dataclasses.is_dataclass(node) and isinstance(node, type):
            hints = typing.get_type_hints(node)
            if part not in hints:
                return False
            node = hints[part]
            args = [a for a in typing.get_args(node) if a is not type(None)]
            if typing.get_origin(node) is not None and len(args) == 1:
                node = args[0]  # Optional[Section]
        else:
            return typing.get_origin(node) is dict  # a free-form section: any key below
    return True


def config_keys(text: str) -> list[str]:
    """Dotted names of the schema's sections that the text names as config keys: in code
    spans and in `--set KEY=VALUE`, whose first part is a top-level section."""
    top = {f.name for f in dataclasses.fields(RunConfig)}
    candidates = []
    for span in code_lines(text):
        candidates += re.findall(r"--set[= ]\"?([a-z0-9_.]+)=", span)
        word = span.split("=")[0].split(":")[0].strip().rstrip(",")
        if KEY.match(word):
            candidates.append(word)
    return [c for c in candidates if c.split(".")[0] in top]


def slug(heading: str) -> str:
    """GitHub's anchor for a heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    text = FENCE.sub("", path.read_text())
    return {slug(m) for m in re.findall(r"^#+ (.*)$", text, re.M)}


def dead_links(page: Path) -> list[str]:
    dead = []
    for target in LINK.findall(FENCE.sub("", page.read_text())):
        if re.match(r"[a-z]+://", target) or target.startswith("mailto:"):
            continue
        file, _, anchor = target.partition("#")
        path = (page.parent / file).resolve() if file else page
        if not path.exists() or (anchor and path.suffix == ".md" and anchor not in anchors(path)):
            dead.append(target)
    return dead


@pytest.mark.parametrize("page", PAGES, ids=_page_id)
def test_every_figure_is_what_its_data_renders(page: Path) -> None:
    text = page.read_text()
    assert render_docs.render_page(text) == text, (
        f"{_page_id(page)}: a figure differs from docs/data (python tools/render_docs.py)"
    )


def test_every_figures_data_says_where_it_came_from() -> None:
    names = {n for page in PAGES for n in render_docs.figures_named(page.read_text())}
    assert names, "the docs show figures"
    for name in names:
        provenance = render_docs.load(name)["provenance"]
        assert {"date", "commit", "build", "host", "command"} <= set(provenance), name
        assert provenance["host"]["cpus"] and provenance["command"], name


@pytest.mark.parametrize("page", PAGES, ids=_page_id)
def test_every_rtctl_command_line_parses(page: Path) -> None:
    text = page.read_text()
    bad = {line: why for line in commands(text, "rtctl") if (why := check_rtctl_line(line))}
    for line in commands(text, "rtctl", inline=True):
        if why := check_rtctl_line(line, mention=True):
            bad[line] = why
    assert not bad, f"{_page_id(page)}: {bad}"


@pytest.mark.parametrize("page", PAGES, ids=_page_id)
def test_every_tool_command_line_names_the_tools_own_flags(page: Path) -> None:
    text = page.read_text()
    shown = commands(text, "python") + commands(text, "python", inline=True)
    lines = [line for line in shown if " tools/" in line]
    bad = {line: why for line in lines if (why := check_tool_line(line))}
    assert not bad, f"{_page_id(page)}: {bad}"


@pytest.mark.parametrize("page", PAGES, ids=_page_id)
def test_every_config_key_named_is_in_the_schema(page: Path) -> None:
    unknown = sorted({k for k in config_keys(page.read_text()) if not schema_has(k)})
    assert not unknown, f"{_page_id(page)} names keys the schema lacks: {unknown}"


@pytest.mark.parametrize("page", PAGES, ids=_page_id)
def test_every_relative_link_resolves(page: Path) -> None:
    assert dead_links(page) == [], _page_id(page)


def test_the_readme_is_a_front_door() -> None:
    assert len((ROOT / "README.md").read_text().splitlines()) <= 250


# -- the checks themselves catch what they exist for ---------------------------------------------
def test_a_wrong_flag_an_unknown_key_and_a_dead_link_are_caught(tmp_path: Path) -> None:
    assert check_rtctl_line("rtctl run --durration 5") == "the parser refuses it"
    assert check_rtctl_line("rtctl run [--durration S]") == "run has no --durration"
    assert check_rtctl_line("rtctl runn") == "no subcommand 'runn'"
    assert check_rtctl_line("rtctl run --duration 5 --set controller.kp=3") is None
    assert check_tool_line("python tools/bench_lockstep.py --builds") is None
    assert check_tool_line("python tools/bench_lockstep.py --bilds") == (
        "tools/bench_lockstep.py has no --bilds"
    )
    text = "Set `controller.kpp` or `--set sim.faults.no_heartbeet=true`; `rtctl.core` is code."
    assert {k for k in config_keys(text) if not schema_has(k)} == {
        "sim.faults.no_heartbeet",
        "controller.kpp",
    }
    assert schema_has("controller.params.gain") and schema_has("sim.plant.inertia")
    page = tmp_path / "page.md"
    (tmp_path / "there.md").write_text("# A heading, here\n")
    page.write_text(
        "[ok](there.md) [ok](there.md#a-heading-here) [gone](missing.md) [bad](there.md#nope)"
    )
    assert dead_links(page) == ["missing.md", "there.md#nope"]
