"""Files written whole or not at all: to a temporary name beside the target, then renamed onto it.

A reader (a resumed sweep, the claims ledger, a user's editor) never sees a half-written file, and a
run stopped by Ctrl-C leaves the previous file, or none, in place.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["write_atomic", "write_text_atomic"]


def write_atomic(path: str | os.PathLike[str], write: Callable[[Path], Any]) -> Path:
    """``write(temporary path)``, then rename the temporary file onto ``path``; returns ``path``.

    The temporary file is removed if ``write`` raises (nothing is renamed then).
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` with :func:`write_atomic`; returns ``path``."""
    return write_atomic(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
