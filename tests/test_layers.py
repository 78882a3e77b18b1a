"""The layers of the library (docs/architecture.md), checked on the code's own imports.

The import graph is read with :mod:`ast`, not by importing. Every library module belongs to one
layer of :data:`LAYERS`, bottom-up; the rules:

* a module imports only its own layer's modules and the layers below it (type-only imports under
  ``if TYPE_CHECKING:`` are not run and are exempt), and no two layers of one rank import each
  other (``certificates`` never imports ``engine``);
* no import circles among the modules (run-time imports);
* no ``_private`` name imported across modules, in the library, experiments/, proofs/ or benchmarks/;
* library imports of the library stand at module level (function-local imports are for heavy
  optional dependencies; the CLI and the lazy public face are the exceptions);
* only :mod:`bvs_theory.plots` imports matplotlib;
* the library does not import its applications (experiments/, proofs/: the CLI aside), and those
  import the library by absolute ``bvs_theory.`` names.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LIBRARY = REPO / "bvs_theory"
#: Bottom-up: (rank, layer, dotted prefixes). Layers of one rank are siblings and may not import each other.
LAYERS: tuple[tuple[int, str, tuple[str, ...]], ...] = (
    (0, "core", ("bvs_theory.core",)),
    (1, "vision", ("bvs_theory.vision",)),
    (2, "arm", ("bvs_theory.arm",)),
    (3, "control", ("bvs_theory.control",)),
    (4, "config", ("bvs_theory.config",)),
    (5, "shipped", ("bvs_theory.shipped",)),
    (6, "engine", ("bvs_theory.engine",)),
    (6, "certificates", ("bvs_theory.certificates",)),
    (7, "plots", ("bvs_theory.plots",)),
    (8, "sweep", ("bvs_theory.sweep",)),
    (9, "design", ("bvs_theory.design",)),
    (10, "prove", ("bvs_theory.prove",)),
    (11, "face", ("bvs_theory",)),
    (12, "cli", ("bvs_theory.cli",)),
)
#: The application packages the library must not import (top-level experiments/ and proofs/).
APPLICATIONS = ("bvs_theory.experiments", "bvs_theory.proofs")
#: Modules that may import the library inside functions: the command line, and the lazy public face.
LOCAL_IMPORTS_ALLOWED = {"bvs_theory.cli", "bvs_theory"}
#: (module, library module) pairs imported inside a function because the import loads a heavy dependency
#: that most users of the module never need: Pinocchio for a config check, matplotlib for figures.
HEAVY_LOCAL_IMPORTS = {("bvs_theory.config", "bvs_theory.arm.robot"), ("bvs_theory.sweep.maps", "bvs_theory.plots"),
                       ("bvs_theory.design.designer", "bvs_theory.plots")}


@dataclass(frozen=True)
class Import:
    line: int
    name: str  # absolute dotted name (for ``from X import y``: X, and X.y separately)
    imported: tuple[str, ...]  # the names taken (``from X import a, b``), empty for ``import X``
    kind: str  # "module" (module level, run time), "local" (inside a function) or "typing" (TYPE_CHECKING)


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[0] in ("experiments", "proofs"):
        parts.insert(0, "bvs_theory")
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def library_modules() -> dict[str, Path]:
    """Dotted name -> file of every library module (``bvs_theory/**/*.py``)."""
    return {_module_name(p): p for p in sorted(LIBRARY.rglob("*.py"))}


def application_modules() -> dict[str, Path]:
    """Dotted name -> file of every module of experiments/ and proofs/."""
    return {_module_name(p): p for folder in ("experiments", "proofs") for p in sorted((REPO / folder).glob("*.py"))}


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def imports(source: str, module: str, is_package: bool = False) -> list[Import]:
    """Every import in ``source``, relative imports resolved against ``module`` (``from X import y``: one
    record of ``X`` with ``imported = ("y",)``; ``y`` may be a submodule); ``importlib.import_module("...")``
    with a literal name counts too."""
    package = module if is_package else module.rpartition(".")[0]
    out: list[Import] = []

    def visit(node: ast.AST, kind: str) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.body:
                visit(child, "typing")
            for child in node.orelse:
                visit(child, kind)
            return
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            kind = "local" if kind == "module" else kind
        if isinstance(node, ast.Import):
            out.extend(Import(node.lineno, alias.name, (), kind) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)] if node.level > 1 else base
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            out.append(Import(node.lineno, stem, tuple(alias.name for alias in node.names), kind))
        elif (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)
              and ((isinstance(node.func, ast.Attribute) and node.func.attr == "import_module")
                   or (isinstance(node.func, ast.Name) and node.func.id in ("import_module", "__import__")))):
            out.append(Import(node.lineno, node.args[0].value, (), "local" if kind == "module" else kind))
        for child in ast.iter_child_nodes(node):
            visit(child, kind)

    visit(ast.parse(source), "module")
    return out


def layer_of(name: str) -> tuple[int, str] | None:
    """(rank, layer) of a dotted library name (the longest matching prefix); None outside the library."""
    best = None
    for rank, layer, prefixes in LAYERS:
        for prefix in prefixes:
            if (name == prefix or name.startswith(prefix + ".")) and (best is None or len(prefix) > best[0]):
                best = (len(prefix), rank, layer)
    return None if best is None else (best[1], best[2])


def _target(name: str, modules: dict[str, Path]) -> str | None:
    """The library module an imported dotted name lives in (``X.y`` with y a function: X)."""
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name or None


def full_names(imp: Import) -> list[str]:
    """The dotted names an import reaches: ``X`` and, for ``from X import y``, ``X.y``."""
    return [imp.name, *(f"{imp.name}.{n}" for n in imp.imported if n != "*")]


def targets(imp: Import, modules: dict[str, Path]) -> set[str]:
    """The library modules an import runs: ``from X import y`` is the module ``X.y`` when there is one,
    else ``X`` (a name defined in it)."""
    if not imp.imported:
        return {t} if (t := _target(imp.name, modules)) else set()
    out = set()
    for n in imp.imported:
        t = f"{imp.name}.{n}" if f"{imp.name}.{n}" in modules else _target(imp.name, modules)
        if t:
            out.add(t)
    return out


def layer_violations(module: str, found: list[Import], modules: dict[str, Path]) -> list[str]:
    """``line: name (why)`` of every import that climbs a layer or crosses to a sibling."""
    own = layer_of(module)
    out = []
    for imp in found:
        for target in sorted(targets(imp, modules)) if imp.kind != "typing" else ():
            other = layer_of(target)
            if target == module or other is None or other == own:
                continue
            if other[0] > own[0]:
                out.append(f"{imp.line}: {target} (layer {other[1]} above {own[1]})")
            elif other[0] == own[0]:
                out.append(f"{imp.line}: {target} (sibling layer {other[1]} of {own[1]})")
    return out


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def connect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return out


def _parsed() -> dict[str, list[Import]]:
    return {name: imports(path.read_text(encoding="utf-8"), name, path.name == "__init__.py")
            for name, path in library_modules().items()}


def _packages_of(name: str) -> set[str]:
    """The packages whose ``__init__`` runs when ``name`` is imported (``a.b.c``: ``a``, ``a.b``)."""
    parts = name.split(".")
    return {".".join(parts[:i]) for i in range(1, len(parts))}


def test_every_library_module_has_a_layer():
    modules = library_modules()
    assert "bvs_theory.plots" in modules and "bvs_theory.control.dp" in modules
    assert not [name for name in modules if layer_of(name) is None]


def test_no_module_imports_a_layer_above_its_own_or_a_sibling():
    modules = library_modules()
    offenders = {name: found for name, imps in _parsed().items()
                 if (found := layer_violations(name, imps, modules))}
    assert not offenders, "\n".join(f"{name}: {', '.join(found)}" for name, found in offenders.items())


def test_no_import_circles():
    modules = library_modules()
    graph = {name: {t for imp in imps if imp.kind != "typing" for t in targets(imp, modules)
                    if t != name and t not in _packages_of(name)}
             for name, imps in _parsed().items()}
    assert circles(graph) == []


def test_nothing_below_config_imports_it_at_run_time():
    config_rank = layer_of("bvs_theory.config")[0]
    offenders = [f"{name}:{imp.line}" for name, imps in _parsed().items() if layer_of(name)[0] < config_rank
                 for imp in imps if imp.kind != "typing" and imp.name.startswith("bvs_theory.config")]
    assert not offenders


def test_library_imports_stand_at_module_level():
    modules = library_modules()
    offenders = [f"{name}:{imp.line} {imp.name}" for name, imps in _parsed().items()
                 if name not in LOCAL_IMPORTS_ALLOWED
                 for imp in imps if imp.kind == "local" and imp.name.startswith("bvs_theory")
                 and not ((found := targets(imp, modules)) and all((name, t) in HEAVY_LOCAL_IMPORTS for t in found))]
    assert not offenders, "\n".join(offenders)


def test_only_plots_imports_matplotlib():
    offenders = [f"{name}:{imp.line}" for name, imps in _parsed().items() if name != "bvs_theory.plots"
                 for imp in imps if imp.name == "matplotlib" or imp.name.startswith("matplotlib.")]
    assert not offenders


def _private_crossings(found: list[Import]) -> list[str]:
    return [f"{imp.line}: {imp.name}.{n}" for imp in found if imp.name.startswith("bvs_theory")
            for n in imp.imported if n.startswith("_") and not n.startswith("__")]


def test_no_private_name_crosses_a_module():
    sources = {**library_modules(), **application_modules(),
               **{f"benchmarks.{p.stem}": p for p in sorted((REPO / "benchmarks").glob("*.py"))}}
    offenders = {name: found for name, path in sources.items()
                 if (found := _private_crossings(imports(path.read_text(encoding="utf-8"), name,
                                                         path.name == "__init__.py")))}
    assert not offenders, offenders


def test_the_library_does_not_import_experiments_or_proofs():
    offenders = {name: [f"{imp.line}: {imp.name}" for imp in imps
                        if any(n == app or n.startswith(f"{app}.") for n in full_names(imp) for app in APPLICATIONS)]
                 for name, imps in _parsed().items() if name != "bvs_theory.cli"}
    assert not {k: v for k, v in offenders.items() if v}


def test_experiments_and_proofs_import_the_library_by_absolute_names():
    offenders = []
    for path in application_modules().values():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.level:
                offenders.append(f"{path.relative_to(REPO)}:{node.lineno}")
    assert not offenders


# --- the checks themselves see what they must ----------------------------------------------------

MODULES = {name: Path(name) for name in ("bvs_theory.core.geometry", "bvs_theory.vision.camera",
                                          "bvs_theory.engine.batch", "bvs_theory.certificates.contraction",
                                          "bvs_theory.config", "bvs_theory.control.dp", "bvs_theory")}


@pytest.mark.parametrize(
    ("source", "module"),
    [
        ("from bvs_theory.vision.camera import Rig\n", "bvs_theory.core.geometry"),  # up
        ("from ..vision import camera\n", "bvs_theory.core.geometry"),  # relative, up
        ("from bvs_theory.engine.batch import simulate\n", "bvs_theory.certificates.contraction"),  # sibling
        ("def f():\n    from bvs_theory.config import Config\n", "bvs_theory.control.dp"),  # up, in a function
        ("import importlib\nimportlib.import_module('bvs_theory.engine.batch')\n", "bvs_theory.vision.camera"),
        ("from bvs_theory import simulate\n", "bvs_theory.control.dp"),  # the public face is the top
    ],
)
def test_a_climbing_import_is_seen(source, module):
    assert layer_violations(module, imports(source, module), MODULES)


@pytest.mark.parametrize(
    ("source", "module"),
    [
        ("from bvs_theory.core.geometry import skew\n", "bvs_theory.vision.camera"),
        ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from bvs_theory.config import Config\n",
         "bvs_theory.control.dp"),
        ("from bvs_theory.vision.camera import Rig\n", "bvs_theory.certificates.contraction"),
    ],
)
def test_a_downward_or_type_only_import_passes(source, module):
    assert layer_violations(module, imports(source, module), MODULES) == []


def test_a_circle_is_found():
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": set()}) == []


def test_kinds_of_import_are_told_apart():
    source = ("from bvs_theory.core import geometry\n"
              "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from bvs_theory.config import Config\n"
              "def f():\n    from bvs_theory.arm import robot\n"
              "from bvs_theory.vision.camera import _private\n")
    kinds = {imp.name: imp.kind for imp in imports(source, "bvs_theory.x")}
    assert targets(imports("from bvs_theory import plots\n", "bvs_theory.x")[0], {"bvs_theory": Path(),
                   "bvs_theory.plots": Path()}) == {"bvs_theory.plots"}
    assert kinds["bvs_theory.core"] == "module" and kinds["bvs_theory.config"] == "typing"
    assert kinds["bvs_theory.arm"] == "local"
    assert _private_crossings(imports(source, "bvs_theory.x")) == ["7: bvs_theory.vision.camera._private"]


def test_importing_the_library_loads_no_experiment_or_proof_module():
    # at run time too: every library module (the CLI aside) imported, and the shipped data listed,
    # without one experiment or proof module (importlib.resources loads only the package's __init__)
    names = sorted(n for n in library_modules() if n != "bvs_theory.cli")
    code = (f"import importlib, sys\nfor n in {names!r}:\n    importlib.import_module(n)\n"
            "from bvs_theory import shipped\n"
            "assert shipped.listing('config') and shipped.listing('sweep') and shipped.listing('design')\n"
            "print(sorted(m for m in sys.modules if m.startswith(('bvs_theory.experiments.', 'bvs_theory.proofs'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_the_public_face_holds_what_a_script_uses():
    import bvs_theory

    for name in ("load_config", "Config", "ConfigError", "simulate", "simulate_batch", "SimResult", "certify",
                 "run_sweep", "run_design"):
        assert name in bvs_theory.__all__
        assert callable(getattr(bvs_theory, name)), name
    from bvs_theory.engine.batch import simulate

    assert bvs_theory.simulate is simulate
    assert set(bvs_theory.__all__) == {"__version__", *bvs_theory._HOMES}  # every lazy name is public, and only those
    with pytest.raises(AttributeError):
        _ = bvs_theory.no_such_name


def test_importing_the_face_loads_none_of_the_engine():
    code = ("import sys, bvs_theory\n"
            "print(sorted(m for m in sys.modules if m.startswith('bvs_theory.') and m != 'bvs_theory.core'"
            " and not m.startswith('bvs_theory.core.')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_every_subpackage_is_installed():
    import tomllib

    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]["packages"])
    found = {_module_name(p) for p in LIBRARY.rglob("__init__.py")} | {"bvs_theory.experiments", "bvs_theory.proofs"}
    assert listed == found


def test_no_import_circles_even_through_type_only_imports():
    # a reader follows ``if TYPE_CHECKING:`` imports too: they close no circle either
    modules = library_modules()
    graph = {name: {t for imp in imps for t in targets(imp, modules) if t != name and t not in _packages_of(name)}
             for name, imps in _parsed().items()}
    assert circles(graph) == []
