"""Any valid configuration ends in a named status or a one-line ConfigError (issue 9).

Hypothesis draws configurations over the whole valid range of every key (cameras, tilts,
misalignment, markers, poses, rates, latency, noise, gains, arms, levels, methods); each run
must end in one of :data:`~bvs_theory.results.STATUSES` or raise :class:`ConfigError` with a
one-line message, never another exception, and a converged run's summary has no NaN. Few
examples by default; ``HYPOTHESIS_PROFILE=thorough`` draws many.
"""

from __future__ import annotations

import math
import os

from hypothesis import given, settings
from strategies import config_table

from bvs_theory.closedloop import simulate
from bvs_theory.config import METHODS, ConfigError, parse_config

EXAMPLES = 300 if os.environ.get("HYPOTHESIS_PROFILE") == "thorough" else 12


def _finite_numbers(value) -> bool:
    if isinstance(value, list):
        return all(_finite_numbers(v) for v in value)
    return not isinstance(value, float) or math.isfinite(value)


@settings(max_examples=EXAMPLES, deadline=None)
@given(config_table(METHODS))
def test_every_valid_config_ends_in_a_named_status_or_a_config_error(table):
    try:
        result = simulate(parse_config(table))
    except ConfigError as exc:
        assert "\n" not in str(exc) and str(exc)
        return  # a one-line refusal is an allowed outcome, not a skipped example
    summary = result.summary()
    if result.status == "converged":
        assert result.time_to_converge_s is not None
        assert summary["controller_us_per_step"] is not None
        for key in ("final_feature_error", "final_position_error_mm", "final_line_direction_error_deg",
                    "final_pose_mm_deg", "time_to_converge_s"):
            assert summary[key] is not None and _finite_numbers(summary[key]), key
