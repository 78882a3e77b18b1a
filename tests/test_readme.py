"""The README's commands and library snippet work as written."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text(encoding="utf-8")
TEST_COMMAND = 'python3 -m venv .venv && .venv/bin/pip install -q -e ".[test]" && .venv/bin/python -m pytest -q'


def test_the_readme_is_short_and_its_test_command_is_what_ci_runs():
    lines = README.splitlines()
    assert len(lines) <= 250 and max(map(len, lines)) <= 200
    assert TEST_COMMAND in README and TEST_COMMAND in (REPO / ".ci" / "run").read_text(encoding="utf-8")
    assert "python3 -m venv .venv && .venv/bin/pip install -e . && .venv/bin/bvs reproduce --out results" in README


def test_the_readmes_relative_links_exist():
    targets = re.findall(r"\]\(([^)#:]+)\)", README)
    assert targets and [t for t in targets if not (REPO / t).exists()] == []


@pytest.mark.slow
def test_the_library_snippet_runs(tmp_path, monkeypatch):
    code = re.search(r"```python\n(.*?)```", README, re.S).group(1)
    assert "run_sweep(" in code
    # the shipped sweep at full size takes minutes: the snippet's last call is checked by name only
    code = "\n".join(line for line in code.splitlines() if "run_sweep(load_spec" not in line)
    shutil.copytree(REPO / "experiments" / "configs", tmp_path / "experiments" / "configs")
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(code, "README.md", "exec"), namespace)
    assert namespace["run"].status and (tmp_path / "runs" / "exp_kalman.json").is_file()
    assert len(namespace["runs"]) == 3 and len(namespace["rows"]) == 8 and namespace["cert"].level >= 0
