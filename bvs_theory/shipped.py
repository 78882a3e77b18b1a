"""Where the shipped configurations, sweep specs and design specs are: package data, found by name.

The files stay in the repository's ``experiments/configs``, ``experiments/sweeps`` and
``experiments/designs`` (the package-dir mapping of ``pyproject.toml`` installs them as package
data of ``bvs_theory.experiments``); this module finds them with :func:`importlib.resources.files`,
so the library reaches its shipped data without importing any experiment module
(``importlib.resources`` loads the package ``bvs_theory.experiments`` itself, whose ``__init__``
holds only paths).

A shipped file is named by its path relative to its kind's directory, with or without ``.toml``:
``paper_exp``, ``paper_exp.toml``, ``arms/ur5`` and ``arms/ur5.toml`` are all the config
``experiments/configs/arms/ur5.toml`` (for ``arms/ur5``). :func:`locate` is the rule of every
command that takes a file: a path that exists wins, then the shipped file of that name.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from importlib.resources import files
from pathlib import Path
from typing import TypeVar

from bvs_theory.config import ConfigError, read_toml

T = TypeVar("T")

__all__ = ["PACKAGE", "KINDS", "directory", "listing", "names", "find", "locate", "load_named"]

#: The package whose data the shipped files are.
PACKAGE = "bvs_theory.experiments"
#: Kind -> its folder in :data:`PACKAGE` (``config`` is searched recursively: ``arms/ur5.toml``).
KINDS: dict[str, str] = {"config": "configs", "sweep": "sweeps", "design": "designs"}
_SUFFIX = ".toml"


def directory(kind: str) -> Path:
    """The directory of the shipped files of ``kind`` (``config``, ``sweep`` or ``design``).

    Raises
    ------
    KeyError
        ``kind`` is not one of :data:`KINDS`.
    """
    if kind not in KINDS:
        raise KeyError(f"unknown kind of shipped file {kind!r}; known: {', '.join(KINDS)}")
    return Path(str(files(PACKAGE) / KINDS[kind]))


def listing(kind: str) -> dict[str, Path]:
    """Name (relative path without ``.toml``, e.g. ``paper_exp``, ``arms/ur5``) -> path, sorted by name.

    Configs are listed with their subfolders; sweeps and designs are one folder each.
    """
    root = directory(kind)
    pattern = f"**/*{_SUFFIX}" if kind == "config" else f"*{_SUFFIX}"
    paths = sorted(root.glob(pattern), key=lambda p: p.relative_to(root).as_posix())
    return {p.relative_to(root).as_posix().removesuffix(_SUFFIX): p for p in paths if p.is_file()}


def names(kind: str) -> list[str]:
    """The shipped file names of ``kind`` as they are spelled on a command line (``paper_exp.toml``)."""
    return [f"{name}{_SUFFIX}" for name in listing(kind)]


def find(kind: str, name: str | os.PathLike[str]) -> Path | None:
    """The shipped file of ``kind`` called ``name`` (with or without ``.toml``); None if there is none."""
    text = Path(name).as_posix().removesuffix(_SUFFIX)
    return listing(kind).get(text)


def locate(kind: str, path: str | os.PathLike[str], what: str | None = None) -> Path:
    """``path`` if it exists, else the shipped file of that name.

    Parameters
    ----------
    kind : str
        ``config``, ``sweep`` or ``design``.
    path : str or path-like
        A file, or a shipped file's name (``paper_exp``, ``paper_exp.toml``, ``arms/ur5.toml``).
    what : str, optional
        How the error names the argument (default: ``path`` itself).

    Returns
    -------
    Path
        ``Path(path)`` when it exists (a path wins over a shipped name), otherwise the shipped file.

    Raises
    ------
    ConfigError
        Neither exists; the message names the shipped choices.
    """
    given = Path(path)
    if given.exists():
        return given
    shipped = find(kind, given)
    if shipped is not None:
        return shipped
    raise ConfigError(f"{what or path}: cannot read: no such file, nor a shipped {kind} of that name "
                      f"(shipped: {', '.join(names(kind))})")


def load_named(kind: str, path: str | os.PathLike[str], parse: Callable[..., T]) -> T:
    """``parse(table, spec_dir=..., name=...)`` of the file :func:`locate` finds for ``path`` (a path, or the
    name of a shipped file of ``kind``): what a sweep or design spec is loaded with."""
    found = locate(kind, path)
    return parse(read_toml(found), spec_dir=found.parent, name=found.stem)
