"""The servo methods: one record per method and the registry every other module reads.

A :class:`Method` holds what the library needs to know about a servo method: its name (the value
of ``[controller] method``), the factory of its Cartesian-level law, the levels it runs at
(``"cartesian"``, ``"torque"``), its legend label and its colour. Configuration validation
(:class:`bvs_theory.config.ControllerConfig`), :func:`bvs_theory.control.make_law`, the sweep
specs (:mod:`bvs_theory.sweep.spec`), the command line and the figures
(:mod:`bvs_theory.plots`) all read :data:`METHODS`; a new method is added with one
:func:`register_method` call::

    from bvs_theory.control.methods import Method, register_method

    register_method(Method(name="dp-half", law=half_gain_dp, levels=("cartesian",),
                           label="DP, half gain", color="tab:orange"))

The torque level is a runner of its own (``tau = g - Kd dq - J5^T Kp S e``: DP's torque law, in
:mod:`bvs_theory.engine.lifecycle`), so only ``dp`` lists ``"torque"``; a registered method runs at
the Cartesian level through its law factory.

Import direction: the registry and the law factories live here, above the laws
(:mod:`bvs_theory.control.base`, :mod:`~bvs_theory.control.dp`, :mod:`~bvs_theory.control.kp`) and
below :mod:`bvs_theory.config`, which validates ``[controller] method`` against it; the laws read the
``[controller]`` section by its attributes only (a type-only import of the configuration).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from bvs_theory.control.base import CartesianLaw, ProbeResult
from bvs_theory.control.dp import DecoupledLaw
from bvs_theory.control.kp import BroydenLaw, KalmanLaw, OracleLaw, PairGate, frame_difference_variance
from bvs_theory.core.registry import Registry

if TYPE_CHECKING:
    from numpy.typing import NDArray

    from bvs_theory.vision.camera import Rig

class ControllerSettings(Protocol):
    """What the law factories read of the ``[controller]`` section (:class:`bvs_theory.config.ControllerConfig`)."""

    gain_per_s: tuple[float, ...]
    kp_lambda_per_s: float
    damping: float
    kp_tuning: str
    estimator_snr: float
    estimator_min_step: float
    kalman_p0: float
    kalman_q: float
    kalman_r: float
    broyden_alpha: float


__all__ = [
    "ControllerSettings",
    "LEVELS",
    "LawFactory",
    "Method",
    "MethodField",
    "METHODS",
    "UnknownMethodError",
    "make_law",
    "register_method",
    "unregister_method",
    "method",
    "method_names",
    "methods_for_level",
    "level_support",
]

#: The levels a method may run at: Cartesian increments at the frame rate, or joint torques.
LEVELS: tuple[str, ...] = ("cartesian", "torque")


class UnknownMethodError(ValueError):
    """No method of that name is registered; the message lists the known names."""


class LawFactory(Protocol):
    """Builds a method's Cartesian-level law after the start-up probing (what
    :func:`bvs_theory.control.make_law` calls).

    Parameters
    ----------
    probe : ProbeResult
        The start-up probing's result (signs ``S``, Jacobian ``J0``, segment lengths).
    controller : ControllerSettings
        ``[controller]``: gains and estimator settings.
    rig : Rig or None
        The true camera rig (only a calibrated reference may read it).
    p2_offset_m : (3,) array or None
        Marker p2 in the tool frame, m.
    believed_rig : Rig or None
        The rig the user believes (``[calibration]``).
    noise_px : float
        The pixel noise the noise-aware laws assume, px.
    """

    def __call__(self, probe: ProbeResult, controller: ControllerSettings, *, rig: Rig | None,
                 p2_offset_m: NDArray[Any] | None, believed_rig: Rig | None, noise_px: float) -> CartesianLaw: ...


@dataclass(frozen=True)
class Method:
    """One servo method.

    Attributes
    ----------
    name : str
        The value of ``[controller] method`` (and of a sweep's ``methods``).
    law : LawFactory
        Builds the method's Cartesian-level law.
    levels : tuple of str
        The levels of :data:`LEVELS` the method runs at.
    label : str
        Legend label in figures (default: the name).
    color : str or None
        Matplotlib colour in comparison figures (None: the axes' colour cycle).
    """

    name: str
    law: LawFactory
    levels: tuple[str, ...] = ("cartesian",)
    label: str = ""
    color: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or self.name != self.name.strip():
            raise ValueError(f"a method's name must be a non-empty string without surrounding blanks, "
                             f"got {self.name!r}")
        if not callable(self.law):
            raise ValueError(f"method {self.name!r}: law must be callable, got {self.law!r}")
        levels = tuple(self.levels)
        if not levels or len(set(levels)) != len(levels) or any(lv not in LEVELS for lv in levels):
            raise ValueError(f"method {self.name!r}: levels must be distinct values of {', '.join(LEVELS)}, "
                             f"got {self.levels!r}")
        object.__setattr__(self, "levels", levels)
        if not self.label:
            object.__setattr__(self, "label", self.name)


_REGISTRY: Registry[Method] = Registry(
    "method", Method,
    lambda name: UnknownMethodError(f"unknown method {name!r}; choose {_names_phrase(method_names())}"))
#: Every registered method by name, in registration order (a read-only view of the registry).
METHODS: Mapping[str, Method] = _REGISTRY.view


#: Add a :class:`Method` to :data:`METHODS` (``register_method(entry, replace=False)``; ValueError if its
#: name is taken), remove one by name (``unregister_method(name)``, e.g. after a test), look one up
#: (``method(name)``; :class:`UnknownMethodError` listing the registered names).
register_method, unregister_method, method = _REGISTRY.register, _REGISTRY.unregister, _REGISTRY.get


def method_names() -> tuple[str, ...]:
    """The names of the registered methods, in registration order."""
    return _REGISTRY.names()


def methods_for_level(level: str) -> tuple[str, ...]:
    """The names of the registered methods that run at ``level``."""
    return tuple(name for name, m in METHODS.items() if level in m.levels)


def level_support(level: str) -> str:
    """Which methods run at ``level``, for error messages: ``"implemented for method 'dp' only"``."""
    names = methods_for_level(level)
    if not names:
        return "implemented for no registered method"
    return f"implemented for method{'s' if len(names) > 1 else ''} {', '.join(map(repr, names))} only"


def _names_phrase(names: tuple[str, ...]) -> str:
    if len(names) <= 1:
        return "".join(names) or "(none registered)"
    return f"{', '.join(names[:-1])} or {names[-1]}"


class MethodField(Mapping[str, Any]):
    """A live read-only view ``name -> one field`` (``"label"``, ``"color"``) of the registered methods.

    Reads :data:`METHODS` on every access, so a method registered later is seen.
    """

    def __init__(self, field: str) -> None:
        self._field = field

    def __getitem__(self, name: str) -> Any:
        try:
            return getattr(METHODS[name], self._field)
        except KeyError:
            raise KeyError(name) from None

    def __iter__(self) -> Iterator[str]:
        return iter(_REGISTRY.names())

    def __len__(self) -> int:
        return len(METHODS)

    def __repr__(self) -> str:
        return f"MethodField({self._field!r}: {dict(self)!r})"


# --- the shipped methods ---------------------------------------------------------------------

def _dp_law(probe: ProbeResult, controller: ControllerSettings, *, rig: Rig | None, p2_offset_m: NDArray[Any] | None,
            believed_rig: Rig | None, noise_px: float) -> CartesianLaw:
    """DP: ``dx = -T K S e`` with the probed signs."""
    return DecoupledLaw(probe.signs, controller.gain_per_s)


def _estimated_kp_law(kind: str, probe: ProbeResult, controller: ControllerSettings, noise_px: float) -> CartesianLaw:
    """KP with an estimated Jacobian (``kind`` = ``"kalman"`` or ``"broyden"``), started at the probed ``J0``."""
    c = controller
    gate, var = None, np.zeros(5)
    if c.kp_tuning == "noise-aware" and noise_px > 0:  # no noise assumed: the fixed law exactly
        var = frame_difference_variance(noise_px, probe.segment_px)
        gate = PairGate(np.asarray(probe.J0, dtype=float), var, c.estimator_snr)
    if kind == "kalman":
        return KalmanLaw(probe.J0, c.kp_lambda_per_s, c.damping, p0=c.kalman_p0, q=c.kalman_q,
                         r=c.kalman_r + var if gate is not None else c.kalman_r,
                         min_step=c.estimator_min_step, gate=gate)
    return BroydenLaw(probe.J0, c.kp_lambda_per_s, c.damping, alpha=c.broyden_alpha,
                      min_step=c.estimator_min_step, gate=gate)


def _kp_kalman_law(probe: ProbeResult, controller: ControllerSettings, *, rig: Rig | None,
                   p2_offset_m: NDArray[Any] | None, believed_rig: Rig | None, noise_px: float) -> CartesianLaw:
    """KP, Kalman-filter Jacobian estimator (the paper's KP)."""
    return _estimated_kp_law("kalman", probe, controller, noise_px)


def _kp_broyden_law(probe: ProbeResult, controller: ControllerSettings, *, rig: Rig | None,
                    p2_offset_m: NDArray[Any] | None, believed_rig: Rig | None, noise_px: float) -> CartesianLaw:
    """KP, Broyden Jacobian estimator."""
    return _estimated_kp_law("broyden", probe, controller, noise_px)


def _kp_oracle_law(probe: ProbeResult, controller: ControllerSettings, *, rig: Rig | None,
                   p2_offset_m: NDArray[Any] | None, believed_rig: Rig | None, noise_px: float) -> CartesianLaw:
    """KP on the true cameras' Jacobian (the calibrated reference)."""
    if rig is None or p2_offset_m is None:
        raise ValueError("kp-oracle needs the true camera rig and marker offset")
    return OracleLaw(rig, p2_offset_m, controller.kp_lambda_per_s, controller.damping)


def _kp_nominal_law(probe: ProbeResult, controller: ControllerSettings, *, rig: Rig | None,
                    p2_offset_m: NDArray[Any] | None, believed_rig: Rig | None, noise_px: float) -> CartesianLaw:
    """KP on the believed cameras' Jacobian (the classical calibrated law)."""
    if believed_rig is None or p2_offset_m is None:
        raise ValueError("kp-nominal needs the calibrated (believed) camera rig and marker offset")
    return OracleLaw(believed_rig, p2_offset_m, controller.kp_lambda_per_s, controller.damping)


for _entry in (
    Method(name="dp", law=_dp_law, levels=("cartesian", "torque"), label="DP (paper's method)", color="tab:red"),
    Method(name="kp-kalman", law=_kp_kalman_law, label="KP, Kalman estimator (paper's KP, ref. 9)",
           color="tab:blue"),
    Method(name="kp-broyden", law=_kp_broyden_law, label="KP, Broyden estimator", color="tab:green"),
    Method(name="kp-oracle", law=_kp_oracle_law, label="KP, true Jacobian (oracle)", color="tab:gray"),
    Method(name="kp-nominal", law=_kp_nominal_law, label="KP, calibrated Jacobian (nominal cameras)",
           color="tab:purple"),
):
    register_method(_entry)
del _entry


def make_law(method: str, probe: ProbeResult, controller_config: ControllerSettings, *, rig: Rig | None = None,
             p2_offset_m: NDArray[Any] | None = None, believed_rig: Rig | None = None,
             noise_px: float = 0.0) -> CartesianLaw:
    """The Cartesian-level law of the registered method ``method`` (:data:`bvs_theory.control.methods.METHODS`:
    ``dp``, ``kp-kalman``, ``kp-broyden``, ``kp-oracle``, ``kp-nominal`` and any registered later).

    Parameters
    ----------
    method : str
        A registered method's name.
    probe : ProbeResult
        The start-up probing's result.
    controller_config : ControllerSettings
        ``[controller]``.
    rig : Rig, optional
        The true camera rig (kp-oracle).
    p2_offset_m : (3,) array, optional
        Marker p2 in the tool frame, m (kp-oracle, kp-nominal).
    believed_rig : Rig, optional
        The calibrated rig (kp-nominal: the classical calibrated image-Jacobian law, the same
        formula on the cameras the user believes).
    noise_px : float
        The pixel noise the noise-aware estimating laws assume
        (:attr:`bvs_theory.config.Config.law_noise_px`); the fixed tuning ignores it.

    Raises
    ------
    bvs_theory.control.methods.UnknownMethodError
        ``method`` is not registered (a ValueError listing the registered names).
    """
    return _REGISTRY.get(method).law(probe, controller_config, rig=rig, p2_offset_m=p2_offset_m,
                                     believed_rig=believed_rig, noise_px=noise_px)
