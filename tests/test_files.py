"""Files written whole or not at all (bvs_theory.core.files)."""

from __future__ import annotations

import pytest

from bvs_theory.core.files import write_atomic, write_text_atomic


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = write_text_atomic(tmp_path / "report.md", "old\n")

    def half_then_fail(tmp):
        tmp.write_text("half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_atomic(path, half_then_fail)
    assert path.read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == ["report.md"]


def test_a_write_replaces_the_file(tmp_path):
    path = tmp_path / "report.md"
    write_text_atomic(path, "old\n")
    assert write_text_atomic(path, "new é\n") == path and path.read_text(encoding="utf-8") == "new é\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.md"]
