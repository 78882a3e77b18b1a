"""Shared pytest set-up: Hypothesis profiles, the paper configuration fixture, checks of bad-input errors.

Profiles: ``ci`` (derandomised, so CI runs are reproducible; selected when the
environment variable CI is set), ``dev`` (default) and ``thorough`` (many examples).
Select with ``HYPOTHESIS_PROFILE=thorough pytest``.
"""

from __future__ import annotations

import copy
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib
import pytest
from hypothesis import HealthCheck, settings

from bvs_theory.cli import main
from bvs_theory.config import ConfigError
from bvs_theory.core.tomlio import to_toml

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


#: The smallest box of rigs of the shipped calibration family (0.1 deg, 0.5 mm, 0.1 %).
SMALL_RIG_BOX = {"misalignment_deg": 0.1, "centre_mm": 0.5, "focal_pct": 0.1}


@pytest.fixture(scope="session")
def robust_core_small():
    """The experiment's verified robust core over :data:`SMALL_RIG_BOX` (about two minutes; shared)."""
    from bvs_theory.certificates.contraction import certify
    from bvs_theory.certificates.uncertainty import RigUncertainty
    from bvs_theory.config import load_config

    return certify(load_config(REPO / "experiments" / "configs" / "paper_exp.toml"), method="verified",
                   uncertainty=RigUncertainty.uniform(**SMALL_RIG_BOX))


def merged_table(base: Mapping[str, Any], **changes: Mapping[str, Any] | None) -> dict[str, Any]:
    """A deep copy of ``base`` with ``section={key: value}`` merged in.

    A section given as None is deleted, and so is a key whose value is None; deleting one that
    ``base`` does not have raises ``KeyError``.
    """
    table = copy.deepcopy(dict(base))
    for section, entries in changes.items():
        if entries is None:
            table.pop(section)
            continue
        for key, value in entries.items():
            if value is None:
                table[section].pop(key)
            else:
                table.setdefault(section, {})[key] = value
    return table


def assert_one_line_error(parse: Callable[[Any], Any], table: Any, pattern: str) -> None:
    """``parse(table)`` raises a :class:`~bvs_theory.config.ConfigError` matching ``pattern``, on one line."""
    with pytest.raises(ConfigError, match=pattern) as info:
        parse(table)
    assert "\n" not in str(info.value)


def refused_on_the_command_line(tmp_path: Path, capsys: pytest.CaptureFixture[str], table: dict[str, Any],
                                command: Sequence[str], *options: str) -> str:
    """Run ``bvs COMMAND FILE --out DIR OPTIONS --quiet`` on ``table`` written as TOML; return its error.

    Asserts that it exits 2 with a one-line error before writing ``DIR``.
    """
    path = tmp_path / "bad.toml"
    path.write_text(to_toml(table))
    out = tmp_path / "out"
    assert main([*command, str(path), "--out", str(out), *options, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert not out.exists()
    return err
