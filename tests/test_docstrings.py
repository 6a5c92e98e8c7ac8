"""Comments say what and why (CONTRIBUTING.md), read from the sources with ``ast`` and ``tokenize``:

* every module docstring of ``orchestrator`` and ``components`` is at most 10 lines;
* a constant's comment (the comment lines right above a module- or class-level assignment) is
  at most 2 lines;
* no comment or docstring holds a measurement: a timing or size beside an arrow (``1.4 -> 2.9
  ms``), a speed-up (``4x faster``, ``12 % slower``), a cost in time (``costs ~8 ms``, ``about
  12 µs per message``) or a machine (``on this machine``). Measurements go to commit bodies and
  docs/performance.md.
"""

from __future__ import annotations

import ast
import io
import re
import tokenize
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("orchestrator", "components")
MAX_MODULE_DOC = 10
MAX_CONSTANT_COMMENT = 2

#: being rewritten by another change: its docstrings are its own until it lands
SKIPPED: set[str] = set()

_NUMBER = r"\d+(?:[.,]\d+)?(?:\s?[-–]\s?\d+(?:\.\d+)?)?"  # 0.06, 1,300, 1.5-6
_TIME = r"(?:ms|µs|us|ns|s)\b"
_AMOUNT = rf"{_NUMBER}\s?(?:{_TIME}|%|[KMG]i?B\b)"  # a time, a share or a size
_ARROW = r"(?:->|→)"
#: name -> what a measurement looks like (matched in one comment block or docstring, its
#: whitespace collapsed, so a measurement broken over lines is found too)
MEASUREMENTS = {
    "before -> after": re.compile(rf"{_AMOUNT}\s?{_ARROW}\s?{_NUMBER}|{_NUMBER}\s?{_ARROW}\s?{_AMOUNT}"),
    "speed-up": re.compile(
        rf"{_NUMBER}\s?(?:x|×|%|times)\s(?:faster|slower|quicker|as fast)\b|\b(?:twice|half) as (?:long|fast|slow)\b",
        re.I,
    ),
    "cost in time": re.compile(
        rf"\b(?:costs?|took|takes?|spends?)\s(?:about\s|~\s?)?{_NUMBER}\s?{_TIME}"
        rf"|(?:about|~)\s?{_NUMBER}\s?(?:ms|µs|us|ns)\s(?:a|per|each)\s"
        rf"|\bin\s(?:about\s|~\s?){_NUMBER}\s?{_TIME}|{_NUMBER}\s?{_TIME}\sfor\s{_NUMBER}\s?{_TIME}",
        re.I,
    ),
    "against": re.compile(rf"{_NUMBER}\s?(?:{_TIME}|%|[KMG]i?B\b)?\s(?:against|instead of|vs\.?)\s{_AMOUNT}"),
    "a machine": re.compile(rf"\bon (?:this|a loaded|an idle|a busy) machine\b|{_NUMBER}\s?{_TIME}\shere\b", re.I),
}


def modules() -> list[Path]:
    return [
        p
        for top in PACKAGES
        for p in sorted((ROOT / top).rglob("*.py"))
        if "__pycache__" not in p.parts and not _skipped(p)
    ]


def _skipped(path: Path) -> bool:
    rel = path.relative_to(ROOT).as_posix()
    return any(rel == s or rel.startswith(s + "/") for s in SKIPPED)


def _docstrings(tree: ast.Module):
    """(first line, text) of every docstring: the module's, each class's and function's."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                if isinstance(first.value.value, str):
                    yield first.lineno, first.value.value


def _comment_blocks(source: str) -> list[tuple[int, int, str]]:
    """(first line, last line, text) of every run of comments on consecutive lines."""
    blocks: list[list] = []
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type != tokenize.COMMENT:
            continue
        line, text = tok.start[0], tok.string.lstrip("#:").strip()
        if blocks and blocks[-1][1] == line - 1:
            blocks[-1][1], blocks[-1][2] = line, blocks[-1][2] + " " + text
        else:
            blocks.append([line, line, text])
    return [tuple(b) for b in blocks]


def module_doc_lines(source: str) -> int:
    """The lines of the module docstring's literal, quotes included (0: none)."""
    tree = ast.parse(source)
    first = tree.body[0] if tree.body else None
    if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(first.value.value, str):
        return first.end_lineno - first.lineno + 1
    return 0


def long_constant_comments(source: str) -> list[tuple[int, int]]:
    """(line of the assignment, lines of its comment) for comments above module- or class-level
    assignments longer than ``MAX_CONSTANT_COMMENT``."""
    lines = source.splitlines()
    tree = ast.parse(source)
    found = []
    for scope in [tree, *(n for n in ast.walk(tree) if isinstance(n, ast.ClassDef))]:
        for node in scope.body:
            if isinstance(node, ast.Assign | ast.AnnAssign):
                i = node.lineno - 2
                while i >= 0 and lines[i].lstrip().startswith("#"):
                    i -= 1
                if node.lineno - 2 - i > MAX_CONSTANT_COMMENT:
                    found.append((node.lineno, node.lineno - 2 - i))
    return found


def measurements(source: str) -> list[tuple[int, str, str]]:
    """(line, kind, the text matched) of every measurement in a comment or docstring."""
    texts = [(line, text) for line, _, text in _comment_blocks(source)]
    texts += list(_docstrings(ast.parse(source)))
    found = []
    for line, text in texts:
        flat = " ".join(text.split())
        for kind, pattern in MEASUREMENTS.items():
            found += [(line, kind, m.group(0)) for m in pattern.finditer(flat)]
    return sorted(found)


def _where(path: Path, line: int) -> str:
    return f"{path.relative_to(ROOT)}:{line}"


# -- the tree ------------------------------------------------------------------------------------


def test_the_scan_sees_the_tree():
    names = {p.relative_to(ROOT).as_posix() for p in modules()}
    assert {"orchestrator/cosim/run/algorithm.py", "components/core/declare.py"} <= names


def test_module_docstrings_are_at_most_ten_lines():
    long = [f"{_where(p, 1)}: {n} lines" for p in modules() if (n := module_doc_lines(p.read_text())) > MAX_MODULE_DOC]
    assert not long, f"module docstrings longer than {MAX_MODULE_DOC} lines (move reference to docs/):\n" + "\n".join(
        long
    )


def test_constant_comments_are_at_most_two_lines():
    long = [
        f"{_where(p, line)}: a comment of {n} lines"
        for p in modules()
        for line, n in long_constant_comments(p.read_text())
    ]
    assert not long, f"constants' comments longer than {MAX_CONSTANT_COMMENT} lines:\n" + "\n".join(long)


def test_no_measurements_in_comments_or_docstrings():
    found = [
        f"{_where(p, line)}: {kind}: {text!r}" for p in modules() for line, kind, text in measurements(p.read_text())
    ]
    assert not found, "measurements belong in commit bodies and docs/performance.md:\n" + "\n".join(found)


# -- the checks themselves, on made-up sources ---------------------------------------------------

MEASURED = [
    "# scoring 1.4 -> 2.9 ms",
    "# the memory log view 0.3 → 0.8 ms",
    "# 0.40 -> 0.29 ms a run",
    "# the overhead 8.9-9.3 -> 8.2-8.6 % (2 workers)",
    "# freeing them cost 0.06-0.07 ms a run",
    "# a whole-array all() first: 5x faster",
    "# about 4x faster than json",
    "# which on our chunks is 12 % faster",
    "# reading the installed metadata costs ~8 ms",
    "# mcap builds every record (about 12 µs per message on this machine)",
    "# a sleep alone overshoots by 50-150 µs on this machine",
    "# two rows take 0.23 ms here",
    "# a T1 run's scoring: 0.52 ->\n# 0.42 ms",
    "# 10 s of VanDerPol in ~0.1 s",
    "# StateSpace, 3 states: 0.65 s for 10 s",
    "# 60 s of T2: 8.1 against 8.7 MB",
    "# after a master it took twice as long",
    "# two rows of 5,001 take less here: 0.23 ms instead of 0.28-0.7 ms",
]
NOT_MEASURED = [
    "# the default step timeout is 60 s",
    "# one simulated second per batch, or 20 ms of wall time",
    "# 60 s at 1 ms is exactly 60,000 steps",
    "# a double from the FMU in ns (0.2 -> exactly 2e8 ns)",
    "# kernel.c: a call per batch (or per 20 ms)",
    "# source -> target copies of 1 slot",
    "# a plain int compares faster",
    "# at most 1 s of samples per flush",
    "# the 10-90 % band over the seeds",
    "# a batch per ~20 ms of wall time",
    "# rows closer than 1 ns against the time base",
    "# the step from t to t + h, 1 ms by default",
]


@pytest.mark.parametrize("comment", MEASURED)
def test_a_measurement_is_found_in_a_comment(comment):
    assert measurements(f"X = 1\n{comment}\nY = 2\n"), comment


@pytest.mark.parametrize("comment", MEASURED)
def test_a_measurement_is_found_in_a_docstring(comment):
    text = comment.replace("# ", "")
    assert measurements(f'def f():\n    """{text}"""\n'), text


@pytest.mark.parametrize("comment", NOT_MEASURED)
def test_semantics_are_not_taken_for_a_measurement(comment):
    assert measurements(f'"""{comment[2:]}"""\n{comment}\nX = 1\n') == []


def test_the_lengths_are_counted_as_written():
    assert module_doc_lines('"""One line."""\n') == 1
    assert module_doc_lines('"""' + "\n" * 9 + '"""\n') == 10
    assert module_doc_lines("import os\n") == 0
    source = "#: one\n#: two\nA = 1\n\n# one\n# two\n# three\nB = 2\n\nclass C:\n    # a\n    # b\n    # c\n    x = 1\n"
    assert long_constant_comments(source) == [(8, 3), (14, 3)]
