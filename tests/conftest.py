"""Shared pytest set-up: Hypothesis profiles and the paper configuration fixture.

Profiles: ``ci`` (derandomised, so CI runs are reproducible; selected when the
environment variable CI is set), ``dev`` (default) and ``thorough`` (many examples).
Select with ``HYPOTHESIS_PROFILE=thorough pytest``.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib
import pytest
from hypothesis import HealthCheck, settings

matplotlib.use("Agg")

settings.register_profile("ci", derandomize=True, deadline=None, max_examples=50, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("dev", deadline=None, max_examples=50)
settings.register_profile("thorough", deadline=None, max_examples=1000)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI") else "dev"))

REPO = Path(__file__).resolve().parents[1]
PAPER_TOML = REPO / "experiments" / "configs" / "paper.toml"


@pytest.fixture(scope="session")
def paper_config():
    from bvs_theory.config import load_config

    return load_config(PAPER_TOML)


@pytest.fixture(scope="session")
def paper_rig(paper_config):
    return paper_config.rig()
