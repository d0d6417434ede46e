"""The docs stay true to the tree: README.md stays a front page (at most 250 lines), every link
between the docs resolves, every `make` target and `stereonav` command (and its options) they
name exists, every path they name in a code span exists, and every `DESIGN §n` the code cites
is a section of docs/design.md."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

from services.cli.main import build_parser

ROOT = Path(__file__).resolve().parents[2]
README = ROOT / "README.md"
DOCS = sorted([README, ROOT / "CONTRIBUTING.md", ROOT / "BENCHMARKS.md", ROOT / "CHANGELOG.md",
               *(ROOT / "docs").glob("*.md")])
README_MAX_LINES = 250

#: Named in the docs and landing from other branches with them: the lock file's `make lock` and
#: the settings page. Each must still be missing here (a test says so); once one lands, delete it.
PENDING_MAKE_TARGETS: frozenset[str] = frozenset()
PENDING_PAGES: frozenset[str] = frozenset()

LINK = re.compile(r"\]\(([^)\s]+)\)")
CODE_SPAN = re.compile(r"`([^`\n]+)`")
MAKE = re.compile(r"(?<![\w-])make ([a-z][\w-]*)")
COMMAND = re.compile(r"(?:^|[\s`/(])stereonav ([a-z][\w-]*(?: [^`\n#|]*)?)")
OPTION = re.compile(r"(?<![\w-])(--[a-z][\w-]*)")
PATH = re.compile(r"(?:shared|services|tests|deploy|docs)/[\w./-]*")
CITE = re.compile(r"DESIGN(?:\.md)? ?§ ?(\d+)")


def _text(path: Path) -> str:
    return path.read_text(encoding="utf-8")


def _code(text: str) -> list[str]:
    """Every inline code span and every line of a fenced block, comments after `#` dropped."""
    spans = CODE_SPAN.findall(re.sub(r"```.*?```", "", text, flags=re.S))
    blocks = re.findall(r"```[^\n]*\n(.*?)```", text, flags=re.S)
    lines = [line.split("#", 1)[0] for block in blocks for line in block.splitlines()]
    return spans + lines


def _make_targets() -> set[str]:
    makefile = _text(ROOT / "Makefile")
    return set(re.findall(r"^([A-Za-z][\w-]*)\s*:(?!=)", makefile, flags=re.M))


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _options(parser: argparse.ArgumentParser) -> set[str]:
    return {s for a in parser._actions for s in a.option_strings}


def test_the_readme_is_a_front_page():
    lines = _text(README).splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md is {len(lines)} lines"
    assert "make demo" in lines[lines.index("## Two commands") + 3]  # the commands come first


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_link_resolves(doc: Path):
    missing = []
    for target in LINK.findall(_text(doc)):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue
        path = (doc.parent / target.split("#", 1)[0]).resolve()
        if str(path.relative_to(ROOT)) not in PENDING_PAGES and not path.exists():
            missing.append(target)
    assert not missing, f"{doc.name} links to what is not there: {missing}"


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_make_target_named_exists(doc: Path):
    named = {t for code in _code(_text(doc)) for t in MAKE.findall(code)}
    unknown = named - _make_targets() - PENDING_MAKE_TARGETS
    assert not unknown, f"{doc.name} names make targets the Makefile lacks: {sorted(unknown)}"


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_stereonav_command_and_option_named_exists(doc: Path):
    commands = _subparsers(build_parser())
    wrong = []
    for code in _code(_text(doc)):
        for line in COMMAND.findall(code):
            words = line.split()
            parser = commands.get(words[0])
            if parser is None:
                wrong.append(f"stereonav {words[0]}")
                continue
            sub = _subparsers(parser)
            if sub and len(words) > 1 and not words[1].startswith(("-", "…")):
                if words[1] not in sub:
                    wrong.append(f"stereonav {words[0]} {words[1]}")
                    continue
                parser = sub[words[1]]
            unknown = set(OPTION.findall(line)) - _options(parser)
            wrong += [f"stereonav {words[0]} {o}" for o in sorted(unknown)]
    assert not wrong, f"{doc.name} names what `stereonav` does not have: {wrong}"


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_path_in_a_code_span_exists(doc: Path):
    spans = CODE_SPAN.findall(_text(doc))
    paths = {s for s in spans if PATH.fullmatch(s) and "<" not in s}
    missing = sorted(p for p in paths if p not in PENDING_PAGES and not (ROOT / p).exists())
    assert not missing, f"{doc.name} names paths that are not in the tree: {missing}"


def test_every_design_section_the_code_cites_exists():
    design = _text(ROOT / "docs" / "design.md")
    sections = set(re.findall(r"^## (\d+)\. ", design, flags=re.M))
    cited: dict[str, set[str]] = {}
    for folder in ("shared", "services", "tests", "deploy"):
        for path in (ROOT / folder).rglob("*.py"):
            for n in CITE.findall(_text(path)):
                cited.setdefault(n, set()).add(str(path.relative_to(ROOT)))
    assert cited, "the code cites no DESIGN section: the pattern no longer matches the comments"
    missing = {n: sorted(files) for n, files in cited.items() if n not in sections}
    assert not missing, f"cited but not in docs/design.md: {missing}"


def test_pending_entries_are_still_missing():
    """An entry that landed is no longer pending: the checks above must cover it."""
    landed = sorted(PENDING_MAKE_TARGETS & _make_targets())
    landed += sorted(p for p in PENDING_PAGES if (ROOT / p).exists())
    assert not landed, f"landed, delete from the PENDING sets of this file: {landed}"
