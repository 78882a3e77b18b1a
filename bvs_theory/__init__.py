"""bvs_theory: uncalibrated visual servoing with a two-camera bi-axial parallel configuration.

The public face: what a script needs, importable from the top::

    from bvs_theory import load_config, simulate, simulate_batch, certify, run_sweep

    config = load_config("experiments/configs/paper_exp.toml")
    result = simulate(config)            # one closed-loop run (a SimResult)
    cert = certify(config)               # the contraction core around the goal

The names load lazily (``bvs --help`` and a sweep worker import only what they use). The
library is a stack of subpackages, one per stage of the data flow, each importing only the ones
below it: :mod:`~bvs_theory.core`, :mod:`~bvs_theory.vision`, :mod:`~bvs_theory.arm`,
:mod:`~bvs_theory.control`, :mod:`~bvs_theory.config`, :mod:`~bvs_theory.engine`,
:mod:`~bvs_theory.certificates`, :mod:`~bvs_theory.sweep`, :mod:`~bvs_theory.design`,
:mod:`~bvs_theory.prove`; plotting lives only in :mod:`bvs_theory.plots`, the command line in
:mod:`bvs_theory.cli`.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from bvs_theory.core.version import __version__

if TYPE_CHECKING:
    from bvs_theory.certificates.contraction import Certificate, assess, certify
    from bvs_theory.config import Config, ConfigError, load_config
    from bvs_theory.control.methods import METHODS, Method, register_method
    from bvs_theory.design.designer import run_design
    from bvs_theory.design.spec import DesignSpec, load_design
    from bvs_theory.engine.batch import simulate, simulate_batch
    from bvs_theory.engine.results import SimResult, Status
    from bvs_theory.sweep.engine import load_results, run_sweep
    from bvs_theory.sweep.spec import SweepSpec, load_spec
    from bvs_theory.vision.features import features, features_of_pose

#: Public name -> the module that defines it.
_HOMES = {
    "load_config": "bvs_theory.config", "Config": "bvs_theory.config", "ConfigError": "bvs_theory.config",
    "simulate": "bvs_theory.engine.batch", "simulate_batch": "bvs_theory.engine.batch",
    "SimResult": "bvs_theory.engine.results", "Status": "bvs_theory.engine.results",
    "certify": "bvs_theory.certificates.contraction", "assess": "bvs_theory.certificates.contraction",
    "Certificate": "bvs_theory.certificates.contraction",
    "run_sweep": "bvs_theory.sweep.engine", "load_results": "bvs_theory.sweep.engine",
    "load_spec": "bvs_theory.sweep.spec", "SweepSpec": "bvs_theory.sweep.spec",
    "run_design": "bvs_theory.design.designer", "load_design": "bvs_theory.design.spec",
    "DesignSpec": "bvs_theory.design.spec",
    "features": "bvs_theory.vision.features", "features_of_pose": "bvs_theory.vision.features",
    "METHODS": "bvs_theory.control.methods", "Method": "bvs_theory.control.methods",
    "register_method": "bvs_theory.control.methods",
}

__all__ = [
    "__version__",
    "load_config", "Config", "ConfigError",
    "simulate", "simulate_batch", "SimResult", "Status",
    "certify", "assess", "Certificate",
    "run_sweep", "load_results", "load_spec", "SweepSpec",
    "run_design", "load_design", "DesignSpec",
    "features", "features_of_pose",
    "METHODS", "Method", "register_method",
]


def __getattr__(name: str) -> Any:
    """Import a public name on first use (PEP 562)."""
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'bvs_theory' has no attribute {name!r}")
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
