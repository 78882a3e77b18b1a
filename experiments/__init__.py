"""Experiments: one module per paper figure or table, and the shipped TOML configurations.

The folders below are package data; the library finds them with :mod:`bvs_theory.shipped`
(``importlib.resources``), never by importing an experiment module, so this ``__init__`` holds
paths only and imports nothing of the library.
"""

from pathlib import Path

#: Directory of the shipped configurations (paper.toml, paper_sim.toml, paper_exp.toml).
CONFIGS = Path(__file__).resolve().parent / "configs"
#: Directory of the shipped sweep specs (calibration.toml, basin.toml, ...; `bvs sweep list`).
SWEEPS = Path(__file__).resolve().parent / "sweeps"

#: Directory of the shipped design specs (experiment.toml, simulation.toml; `bvs design`).
DESIGNS = Path(__file__).resolve().parent / "designs"

__all__ = ["CONFIGS", "SWEEPS", "DESIGNS"]
