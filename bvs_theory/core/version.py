"""The package version, and the git commit of the code when it runs from a checkout.

Every saved result (a run's metadata, a sweep, a design, the claims ledger) records
:func:`provenance`, so that a file says which code made it.
"""

from __future__ import annotations

import functools
import subprocess
from pathlib import Path

__all__ = ["__version__", "git_commit", "provenance"]

__version__ = "0.2.0"


@functools.cache
def git_commit() -> str | None:
    """The commit of the checkout this package runs from (``-dirty`` appended when the tree has
    uncommitted changes), or None outside a git checkout (an installed wheel) or without git."""
    root = Path(__file__).resolve().parents[2]
    if not (root / ".git").exists():
        return None
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return f"{head}-dirty" if dirty else head


def provenance() -> dict[str, str | None]:
    """``{"bvs_theory_version": ..., "git_commit": ...}``: what every saved result records."""
    return {"bvs_theory_version": __version__, "git_commit": git_commit()}
