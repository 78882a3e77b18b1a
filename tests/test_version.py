"""Every saved result says which code made it: the version and, in a git checkout, the commit."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from bvs_theory.core import version
from bvs_theory.core.version import __version__, git_commit, provenance

REPO = Path(__file__).resolve().parents[1]


def test_the_version_is_the_installed_distributions():
    from importlib.metadata import version as installed

    assert installed("bvs_theory") == __version__


@pytest.mark.skipif(shutil.which("git") is None or not (REPO / ".git").exists(), reason="not a git checkout")
def test_the_commit_is_heads():
    head = subprocess.run(["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True,
                          check=True).stdout.strip()
    assert git_commit() in (head, f"{head}-dirty")
    assert provenance() == {"bvs_theory_version": __version__, "git_commit": git_commit()}


def test_outside_a_checkout_the_commit_is_none(monkeypatch, tmp_path):
    fake = tmp_path / "site-packages" / "bvs_theory" / "core" / "version.py"
    fake.parent.mkdir(parents=True)
    monkeypatch.setattr(version, "__file__", str(fake))
    version.git_commit.cache_clear()
    try:
        assert version.git_commit() is None
    finally:
        version.git_commit.cache_clear()


def test_a_ledger_carries_the_stamp(tmp_path):
    from bvs_theory.experiments.claims import write

    write([], tmp_path)
    stored = json.loads((tmp_path / "claims.json").read_text())
    assert stored == {**provenance(), "claims": []}
    assert f"bvs_theory {__version__}" in (tmp_path / "claims.md").read_text()
