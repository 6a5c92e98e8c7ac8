"""docs/fmus.md's generated tables are current and the README's Python examples run."""

from __future__ import annotations

import re
import textwrap

from components.core.docs import BEGIN, END, tables
from orchestrator.paths import ROOT

README = (ROOT / "README.md").read_text()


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
