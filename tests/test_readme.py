"""The documentation is current and its links resolve: docs/fmus.md's generated tables match the
declarations, the README's Python examples run, and every relative Markdown link (and every
docs/ page cited in code) names an existing file and, with an #anchor, an existing heading."""

from __future__ import annotations

import re
import textwrap
from pathlib import Path

import pytest

from components.core.docs import BEGIN, END, tables
from orchestrator.paths import ROOT

README = (ROOT / "README.md").read_text()
PAGES = sorted([ROOT / "README.md", ROOT / "CONTRIBUTING.md", ROOT / "CHANGELOG.md", *(ROOT / "docs").glob("*.md")])
PAGES += sorted((ROOT / "data").rglob("*.md"))
FENCE = re.compile(r"^ *(```|~~~).*?^ *\1 *$", re.S | re.M)
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?: +\"[^\"]*\")?\)")
HEADING = re.compile(r"^(#{1,6}) +(.+?) *#* *$", re.M)


def anchor(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, links reduced to their text, every character
    other than letters, digits, ``_``, ``-`` and spaces dropped, spaces turned into hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading).lower()
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def anchors(page: Path) -> set[str]:
    found: set[str] = set()
    for _, text in HEADING.findall(FENCE.sub("", page.read_text())):
        slug = base = anchor(text)
        n = 0
        while slug in found:  # GitHub numbers repeated headings: x, x-1, x-2
            n += 1
            slug = f"{base}-{n}"
        found.add(slug)
    return found


def links(page: Path) -> list[str]:
    """Link targets outside code: fenced blocks dropped, brackets inside code spans neutralised."""
    text = FENCE.sub("", page.read_text())
    text = re.sub(r"`[^`\n]*`", lambda m: re.sub(r"[\[\]()]", "", m.group(0)), text)
    return LINK.findall(text)


def broken(page: Path, target: str) -> str | None:
    if re.match(r"[a-z][a-z0-9+.-]*:", target):  # https:, mailto: ...
        return None
    path, _, fragment = target.partition("#")
    file = (page.parent / path).resolve() if path else page
    if not file.exists():
        return f"{target}: no such file"
    if fragment and file.suffix == ".md" and fragment not in anchors(file):
        return f"{target}: no heading #{fragment} in {file.relative_to(ROOT)}"
    return None


def test_anchor_follows_githubs_rule():
    assert anchor("Writing: the `.part` file and the flush per simulated second") == (
        "writing-the-part-file-and-the-flush-per-simulated-second"
    )
    assert anchor("I&I observer (pendulum)") == "ii-observer-pendulum"
    assert anchor("Study outputs and metrics.json") == "study-outputs-and-metricsjson"
    assert anchor("`frictwin export-ssp`, `frictwin export-fmu`") == "frictwin-export-ssp-frictwin-export-fmu"
    assert anchor("FMI 3.0 clocks") == "fmi-30-clocks"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page):
    found = links(page)
    problems = [p for p in (broken(page, t) for t in found) if p]
    assert not problems, f"{page.relative_to(ROOT)}: " + "; ".join(problems)


def test_docs_cited_in_code_exist():
    cited = re.compile(r"\bdocs/([\w-]+\.md)(?:#([\w-]+))?")
    problems = []
    for source in [*ROOT.glob("[!.]*/**/*.py"), *ROOT.glob("[!.]*/**/*.toml"), ROOT / "Makefile"]:
        if ".venv" in source.parts or "build" in source.parts:
            continue
        for name, fragment in cited.findall(source.read_text()):
            target = f"{name}#{fragment}" if fragment else name
            problem = broken(ROOT / "docs" / "README.md", target)
            if problem:
                problems.append(f"{source.relative_to(ROOT)}: docs/{problem}")
    assert not problems, "; ".join(problems)


def test_fmu_tables_are_generated_from_the_declarations():
    section = (ROOT / "docs" / "fmus.md").read_text().split(BEGIN)[1].split(END)[0].strip()
    assert section == tables().strip(), "run: make readme"


def test_readme_stepper_example_runs():
    block = re.search(r"```python\n( *from components import load\n.*?)\n *```", README, re.S).group(1)
    code = textwrap.dedent(block)
    namespace: dict = {}
    exec(code, namespace)
    assert namespace["plant"].get("x2") > 0.0


def test_readme_python_api_example_runs(tmp_path, monkeypatch):
    block = re.search(r"```python\n(from orchestrator import compare_logs.*?)\n```", README, re.S).group(1)
    (tmp_path / "data").symlink_to(ROOT / "data")
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(block, namespace)
    assert namespace["result"].status == "completed" and namespace["result"].samples == 5001
    assert len(namespace["x1"]) == 5001 and namespace["t_ns"][-1] == 5_000_000_000
