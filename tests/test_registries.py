"""Registries, not if-chains (item 5): a method and a sweep distribution are each added in one place.

A method registered here (a law whose increment is zero) runs end to end through
:func:`bvs_theory.engine.lifecycle.simulate` on a shipped configuration at the Cartesian level, is
known to config validation, the sweep specs and the figures' labels and colours, and is
refused at the torque level with a message saying which methods run there. A distribution
registered here is parsed, validated and drawn by a sweep spec. Every registration is
removed after its test (fixtures).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from bvs_theory import plots
from bvs_theory.config import ConfigError, load_config, parse_config, read_toml
from bvs_theory.control import DecoupledLaw, make_law
from bvs_theory.control import methods as registry
from bvs_theory.control.methods import Method, UnknownMethodError
from bvs_theory.engine.batch import simulate
from bvs_theory.experiments import CONFIGS
from bvs_theory.sweep import distributions
from bvs_theory.sweep import spec as sweep_spec
from bvs_theory.sweep.distributions import DistributionKind, ParseContext
from bvs_theory.sweep.spec import DrawContext

SHIPPED = CONFIGS / "paper_exp.toml"
ZERO = "test-zero"


class ZeroLaw:
    """A Cartesian law that never moves the arm."""

    def step(self, e: np.ndarray, frame: Any, period_s: float) -> np.ndarray:
        return np.zeros(5)


def _registrations(register: Callable[[Any], None], unregister: Callable[[str], None],
                   table: Callable[[], Any]) -> Iterator[Callable[[Any], Any]]:
    """Yield ``add(entry)``, which registers ``entry``; afterwards unregister every added name still in ``table()``."""
    added: list[str] = []

    def add(entry: Any) -> Any:
        register(entry)
        added.append(entry.name)
        return entry

    yield add
    for name in added:
        if name in table():
            unregister(name)


@pytest.fixture
def register_method() -> Iterator[Callable[[Method], Method]]:
    """``register(entry)``: register a method for the test; removed afterwards."""
    yield from _registrations(registry.register_method, registry.unregister_method, lambda: registry.METHODS)


@pytest.fixture
def register_distribution() -> Iterator[Callable[[DistributionKind], DistributionKind]]:
    """``register(entry)``: register a sweep distribution for the test; removed afterwards."""
    yield from _registrations(distributions.register_distribution, distributions.unregister_distribution,
                              lambda: distributions.DISTRIBUTIONS)


@pytest.fixture
def zero_method(register_method) -> list[dict[str, Any]]:
    """Register :data:`ZERO` (a :class:`ZeroLaw`); returns the list of the factory's calls."""
    calls: list[dict[str, Any]] = []

    def factory(probe, controller, *, rig, p2_offset_m, believed_rig, noise_px):
        calls.append({"probe": probe, "controller": controller, "rig": rig, "p2_offset_m": p2_offset_m,
                      "believed_rig": believed_rig, "noise_px": noise_px})
        return ZeroLaw()

    register_method(Method(name=ZERO, law=factory, levels=("cartesian",), label="Zero increment (test)",
                           color="tab:olive"))
    return calls


def _short(duration_s: float = 0.5):
    cfg = load_config(SHIPPED)
    return dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, duration_s=duration_s))


# --- methods ---------------------------------------------------------------------------------

def test_a_registered_method_runs_end_to_end_at_the_cartesian_level(zero_method):
    cfg = _short()
    result = simulate(cfg, method=ZERO, progress=False)
    assert len(zero_method) == 1  # the registered factory built the law, once, with what make_law passes
    call = zero_method[0]
    assert call["controller"].method == ZERO and call["rig"] is not None and call["believed_rig"] is not None
    np.testing.assert_allclose(call["p2_offset_m"], cfg.markers.p2_offset_m)
    assert result.metadata["method"] == ZERO and result.metadata["level"] == "cartesian"
    assert result.status == "timeout"  # a law that never moves never converges
    np.testing.assert_array_equal(result.dx_cmd, 0.0)
    assert np.abs(result.q - result.q[0]).max() < 1e-12  # the arm stays where the probing left it
    moved = simulate(cfg, method="dp", progress=False)  # the shipped law on the same config does move it
    assert np.abs(moved.q - moved.q[0]).max() > 1e-3


def test_a_registered_method_is_refused_at_the_torque_level_with_a_clear_error(zero_method):
    with pytest.raises(ConfigError, match=r"\[controller\] level = 'torque' is implemented for method 'dp' only, "
                                          r"got method 'test-zero'") as info:
        simulate(_short(), method=ZERO, level="torque", progress=False)
    assert "\n" not in str(info.value)
    assert not zero_method  # refused before any law was built


def test_a_registered_method_is_known_to_config_sweep_and_figures(zero_method):
    table = read_toml(SHIPPED)
    table["controller"]["method"] = ZERO
    assert parse_config(table).controller.method == ZERO
    import bvs_theory.config as config

    assert ZERO in config.METHODS  # the live list of names
    assert plots.METHOD_LABELS[ZERO] == "Zero increment (test)" and plots.METHOD_COLORS[ZERO] == "tab:olive"
    assert plots.method_label(ZERO) == "Zero increment (test)"
    spec = {"sweep": {"base": "paper_exp.toml", "methods": ["dp", ZERO], "samples": 1}}
    assert sweep_spec.parse_spec(spec).methods == ("dp", ZERO)
    spec["sweep"]["levels"] = ["cartesian", "torque"]
    with pytest.raises(ConfigError, match=r"\[sweep\] levels: 'torque' is implemented for method 'dp' only"):
        sweep_spec.parse_spec(spec)


def test_an_unregistered_method_is_unknown_everywhere_with_the_known_names(register_method):
    register_method(Method(name="test-gone", law=lambda *a, **k: ZeroLaw()))
    registry.unregister_method("test-gone")
    with pytest.raises(UnknownMethodError, match=r"unknown method 'test-gone'; choose dp, kp-kalman, .* or kp-nominal"):
        registry.method("test-gone")
    with pytest.raises(ValueError, match=r"unknown method 'test-gone'"):
        make_law("test-gone", None, None)
    table = read_toml(SHIPPED)
    table["controller"]["method"] = "test-gone"
    with pytest.raises(ConfigError, match=r"\[controller\] method must be one of dp, kp-kalman"):
        parse_config(table)


def test_the_registry_refuses_bad_entries(register_method):
    with pytest.raises(ValueError, match="already registered"):
        register_method(Method(name="dp", law=lambda *a, **k: ZeroLaw()))
    with pytest.raises(ValueError, match="levels must be distinct values of cartesian, torque"):
        Method(name="test-bad", law=lambda *a, **k: ZeroLaw(), levels=("joint",))
    with pytest.raises(ValueError, match="law must be callable"):
        Method(name="test-bad", law=None)
    assert registry.method("dp").levels == ("cartesian", "torque")
    assert registry.methods_for_level("torque") == ("dp",)
    assert Method(name="test-unlabelled", law=lambda *a, **k: ZeroLaw()).label == "test-unlabelled"


def test_the_shipped_laws_come_from_the_registry(paper_config):
    """make_law dispatches through the registry: the DP entry builds DP with the probed signs and gains."""
    from bvs_theory.control import ProbeResult

    probe = ProbeResult(-np.ones(5), np.eye(5), np.ones(5))
    law = make_law("dp", probe, paper_config.controller)
    assert isinstance(law, DecoupledLaw)
    np.testing.assert_array_equal(law.signs, probe.signs)
    assert [registry.METHODS[m].label for m in ("dp", "kp-kalman")] == ["DP (paper's method)",
                                                                       "KP, Kalman estimator (paper's KP, ref. 9)"]


# --- sweep distributions ---------------------------------------------------------------------

def _parse_ends(param: Any, ctx: ParseContext) -> tuple[float, float]:
    lo, hi = distributions.parse_range(param, ctx.where)
    if not isinstance(ctx.base_value, float):
        raise ctx.fail(f"applies to float scalars, not {ctx.key}")
    for end in (lo, hi):
        ctx.validate(end)
    return lo, hi


def _draw_ends(rng: np.random.Generator, param: tuple[float, float],
               ctx: DrawContext) -> tuple[dict[str, Any], dict[str, float]]:
    end = int(rng.integers(2))
    return {ctx.key: param[end]}, {f"{ctx.key}.end": float(end)}


ENDS = DistributionKind("test-ends", "float scalar", "lo or hi, equally likely", _parse_ends, _draw_ends,
                        lambda key, param: (f"{key}.end",))
SPEC = {"sweep": {"base": "paper_exp.toml", "methods": ["dp", "kp-kalman"], "samples": 8, "seed": 3},
        "random": {"sensing.pixel_noise_px": {"test-ends": [0.25, 0.75]},
                   "markers.p2_offset_mm": {"direction": 80.0}}}


def test_a_registered_distribution_is_parsed_and_drawn_by_a_sweep_spec(register_distribution):
    register_distribution(ENDS)
    spec = sweep_spec.parse_spec(copy.deepcopy(SPEC))
    assert dict(spec.random)["sensing.pixel_noise_px"] == distributions.Distribution("test-ends", (0.25, 0.75))
    assert spec.varied() == ["sensing.pixel_noise_px.end", "markers.p2_offset_mm.polar_deg"]
    ends = set()
    for draw in range(spec.n_draws):
        values, columns = sweep_spec.draw_values(spec, draw)
        end = int(columns["sensing.pixel_noise_px.end"])
        assert values["sensing.pixel_noise_px"] == columns["sensing.pixel_noise_px"] == (0.25, 0.75)[end]
        ends.add(end)
        for run_id in range(draw * 2, draw * 2 + 2):  # both methods of the draw see the drawn value
            assert sweep_spec.run_config(spec, run_id).sensing.pixel_noise_px == (0.25, 0.75)[end]
    assert ends == {0, 1}
    # the other keys' draws do not depend on the new distribution (one random stream per key)
    without = copy.deepcopy(SPEC)
    without["random"]["sensing.pixel_noise_px"] = {"uniform": [0.25, 0.75]}
    other = sweep_spec.parse_spec(without)
    assert all(sweep_spec.draw_values(spec, k)[0]["markers.p2_offset_mm"]
               == sweep_spec.draw_values(other, k)[0]["markers.p2_offset_mm"] for k in range(spec.n_draws))


def test_a_registered_distribution_validates_its_parameter(register_distribution):
    register_distribution(ENDS)
    bad = copy.deepcopy(SPEC)
    bad["random"]["sensing.pixel_noise_px"] = {"test-ends": [0.25, -1.0]}
    with pytest.raises(ConfigError, match=r"\[random\] 'sensing.pixel_noise_px' test-ends: lo > hi"):
        sweep_spec.parse_spec(bad)
    bad["random"]["sensing.pixel_noise_px"] = {"test-ends": [-1.0, 0.5]}
    with pytest.raises(ConfigError, match=r"test-ends: sensing.pixel_noise_px = -1.0 gives an invalid config"):
        sweep_spec.parse_spec(bad)
    bad["random"] = {"markers.p2_offset_mm": {"test-ends": [0.0, 1.0]}}
    with pytest.raises(ConfigError, match=r"test-ends: applies to float scalars, not markers.p2_offset_mm"):
        sweep_spec.parse_spec(bad)


def test_an_unregistered_distribution_is_unknown(register_distribution):
    register_distribution(ENDS)
    distributions.unregister_distribution("test-ends")
    with pytest.raises(ConfigError, match=r"unknown distribution 'test-ends'; allowed: uniform, choice, scale"):
        sweep_spec.parse_spec(copy.deepcopy(SPEC))
    with pytest.raises(ValueError, match="already registered"):
        register_distribution(distributions.DISTRIBUTIONS["uniform"])


def test_the_module_docs_list_every_shipped_distribution():
    for name in distributions.DISTRIBUTIONS:
        assert f"``{name}``" in sweep_spec.__doc__
