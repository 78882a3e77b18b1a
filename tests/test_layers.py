"""The layers (docs: /work/shared/DESIGN.md): the library does not import its applications.

Nothing under ``bvs_theory/`` (its modules and ``controllers/``) imports ``bvs_theory.experiments``
or ``bvs_theory.proofs`` (top-level ``experiments/`` and ``proofs/``, mapped into the package by
``pyproject.toml``), at module level or inside a function; ``cli.py``, the application edge, is
the one exception. The import graph is read with :mod:`ast`, not by importing.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LIBRARY = REPO / "bvs_theory"
#: The application packages the library must not import.
APPLICATIONS = ("bvs_theory.experiments", "bvs_theory.proofs")
#: The application edge: the command line may import them.
EXEMPT = {"bvs_theory.cli"}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def library_modules() -> dict[str, Path]:
    """Dotted name -> file of every library module: ``bvs_theory/*.py`` and ``bvs_theory/controllers/*.py``."""
    paths = sorted(LIBRARY.glob("*.py")) + sorted((LIBRARY / "controllers").glob("*.py"))
    return {_module_name(p): p for p in paths}


def imported_names(source: str, module: str, is_package: bool = False) -> list[tuple[int, str]]:
    """(line, absolute dotted name) of every import in ``source``, wherever it stands (module level,
    functions, ``if TYPE_CHECKING``), relative imports resolved against ``module``; ``from X import y``
    yields both ``X`` and ``X.y`` (``y`` may be a submodule), and ``importlib.import_module("...")`` with
    a literal name counts too."""
    package = module if is_package else module.rpartition(".")[0]
    out: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            out.append((node.lineno, stem))
            out += [(node.lineno, f"{stem}.{alias.name}") for alias in node.names if alias.name != "*"]
        elif (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)
              and ((isinstance(node.func, ast.Attribute) and node.func.attr == "import_module")
                   or (isinstance(node.func, ast.Name) and node.func.id in ("import_module", "__import__")))):
            name = node.args[0].value
            if name.startswith(".") and len(node.args) > 1:  # import_module(".x", package) is not resolved
                continue
            out.append((node.lineno, name))
    return out


def violations(source: str, module: str, is_package: bool = False) -> list[str]:
    """``line: name`` of every import of an application package in ``source``."""
    return [f"{line}: {name}" for line, name in imported_names(source, module, is_package)
            if any(name == app or name.startswith(f"{app}.") for app in APPLICATIONS)]


def test_the_library_does_not_import_experiments_or_proofs():
    modules = library_modules()
    assert "bvs_theory.plots" in modules and "bvs_theory.controllers.dp" in modules
    offenders = {}
    for name, path in modules.items():
        if name in EXEMPT:
            continue
        found = violations(path.read_text(encoding="utf-8"), name, path.name == "__init__.py")
        if found:
            offenders[str(path.relative_to(REPO))] = found
    assert not offenders, "library modules importing experiments/proofs:\n" + "\n".join(
        f"  {path}: line {', line '.join(found)}" for path, found in offenders.items())


def test_the_cli_is_the_edge():
    # the exemption is used: the CLI runs the proofs and the reproduction
    path = LIBRARY / "cli.py"
    assert violations(path.read_text(encoding="utf-8"), "bvs_theory.cli")


@pytest.mark.parametrize(
    ("source", "module"),
    [
        ("from .experiments import CONFIGS\n", "bvs_theory.plots"),
        ("from .experiments.fig11_feature_errors import data\n", "bvs_theory.plots"),
        ("from . import experiments\n", "bvs_theory.design"),
        ("from . import proofs as p\n", "bvs_theory.design"),
        ("from ..experiments import runs\n", "bvs_theory.controllers.dp"),
        ("from .. import proofs\n", "bvs_theory.controllers.kp"),
        ("import bvs_theory.experiments.runs\n", "bvs_theory.sweep"),
        ("from bvs_theory import experiments\n", "bvs_theory.sweep"),
        ("from bvs_theory.proofs.run_all import run_proofs\n", "bvs_theory.sweep"),
        ("def f():\n    from .experiments.fig07_08_feature_tracks import PAIRED\n    return PAIRED\n",
         "bvs_theory.plots"),
        ("if True:\n    import bvs_theory.proofs as p\n", "bvs_theory.sweep"),
        ("import importlib\nm = importlib.import_module('bvs_theory.experiments.runs')\n", "bvs_theory.sweep"),
        ("from .experiments import CONFIGS\n", "bvs_theory"),  # __init__: relative to the package itself
    ],
)
def test_every_form_of_import_is_seen(source, module):
    assert violations(source, module, is_package=module == "bvs_theory")


@pytest.mark.parametrize(
    ("source", "module"),
    [
        ("from .plots import save_figure\n", "bvs_theory.sweep_maps"),
        ("from . import plots\n", "bvs_theory.sweep_maps"),
        ("from ..features import SELECT5\n", "bvs_theory.controllers.dp"),
        ("import experiments\n", "bvs_theory.sweep"),  # not this package's
        ("from .experimental import x\n", "bvs_theory.sweep"),  # a prefix is not the package
        ("PACKAGE = 'bvs_theory.experiments'\n", "bvs_theory.shipped"),  # data lookups are no import
    ],
)
def test_other_imports_pass(source, module):
    assert violations(source, module) == []


def test_importing_the_library_loads_no_experiment_or_proof_module():
    # at run time too: every library module (the CLI aside) imported, and the shipped data listed,
    # without one experiment or proof module (importlib.resources loads only the package's __init__)
    names = sorted(n for n in library_modules() if n not in EXEMPT)
    code = (f"import importlib, sys\nfor n in {names!r}:\n    importlib.import_module(n)\n"
            "from bvs_theory import shipped\n"
            "assert shipped.listing('config') and shipped.listing('sweep') and shipped.listing('design')\n"
            "print(sorted(m for m in sys.modules if m.startswith(('bvs_theory.experiments.', 'bvs_theory.proofs'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
