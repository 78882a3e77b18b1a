"""Any valid configuration ends in a named status or a one-line ConfigError.

Hypothesis draws configurations over the whole valid range of every key (cameras, tilts,
misalignment, markers, poses, rates, latency, noise, gains, arms, levels, methods); each run
must end in one of :data:`~bvs_theory.engine.results.STATUSES` or raise :class:`ConfigError` with a
one-line message, never another exception, and a converged run's summary has no NaN. Few
examples by default; ``HYPOTHESIS_PROFILE=thorough`` draws many.

The strategy's tables are valid configurations (parsed only, many examples), and a per-joint
key of the wrong length for the arm is refused whatever the level (item 8).
"""

from __future__ import annotations

import math
import os

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from strategies import ARM_DOF, config_table

from bvs_theory.arm.robot import joint_count
from bvs_theory.config import METHODS, ConfigError, parse_config
from bvs_theory.engine.batch import simulate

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


def test_the_strategy_knows_the_joints_of_its_arms():
    assert {arm: joint_count(arm) for arm in ARM_DOF} == ARM_DOF


@settings(max_examples=5 * EXAMPLES, deadline=None)
@given(config_table(METHODS))
def test_every_drawn_table_is_a_valid_config(table):
    config = parse_config(table)
    if config.controller.torque_kd is not None:
        assert len(config.controller.torque_kd) == ARM_DOF[config.robot.model]


@settings(max_examples=5 * EXAMPLES, deadline=None)
@given(config_table(METHODS), st.integers(1, 9), st.data())
def test_a_per_joint_key_of_the_wrong_length_is_refused_whatever_the_level(table, n, data):
    arm = table["robot"]["model"]
    dof = ARM_DOF[arm]
    if n == dof:
        n = dof + data.draw(st.sampled_from((-1, 1)))
    table["controller"]["torque_kd"] = [1.0] * n
    with pytest.raises(ConfigError, match=rf"^\[controller\] torque_kd has {n} values, {arm} has {dof} joints$"):
        parse_config(table)
    table["controller"]["torque_kd"] = [1.0] * dof
    assert parse_config(table).controller.torque_kd == (1.0,) * dof
