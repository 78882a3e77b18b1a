"""The projection of docs/theory/cameras.md, docs/theory/features.md in SymPy, with the conventions of the numeric code.

Symbols are named as in docs/theory/: the tool point ``(X_w, Y_w, Z_w)``, the optical
centres ``(x_1, y_1, z_1)`` and ``(x_2, y_2, z_2)``, the tilts ``psi_1, psi_2``, the
intrinsics ``a_x, a_y, u_0, v_0`` (shared by both cameras, as in the paper's rig) and the
step ``Delta``. All are real; positivity (``a_x, a_y > 0``, ``Zc > 0``) is never baked into
a symbol: it is an explicit assumption of each claim, so that the prover can be asked to
drop it.

Conventions (shared with :mod:`bvs_theory.vision.camera`, and tested to agree numerically):

* ``R_wc1 = Rx(psi_1) B1``, ``R_wc2 = Ry(psi_2) B2`` with ``B1, B2`` taken from
  :data:`bvs_theory.vision.camera.B1`, :data:`bvs_theory.vision.camera.B2`; optional misalignment
  ``Rx(a) Ry(b) Rz(c)`` on the right;
* ``Pc = R_wc^T (P - t)``, ``u = a_x Xc/Zc + u_0``, ``v = a_y Yc/Zc + v_0`` (paper eq. 3);
* a difference ``Δf`` is ``f(P' + Δ e_k) - f(P')``: the symbols ``(X_w, Y_w, Z_w)`` denote the
  *previous* point ``P'_w`` of the paper and the current one is ``P'_w + Delta e_k``;
* line directions ``n(ϕ, φ) = (sin ϕ cos φ, sin ϕ sin φ, cos ϕ)`` (paper eq. 20), symbols
  ``varphi`` (polar angle ϕ from world z) and ``phi`` (azimuth φ).

Units: metres, radians, pixels (SI inside, as in docs/theory/conventions.md).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from functools import cache

import numpy as np
import sympy as sp
from numpy.typing import NDArray

from bvs_theory.vision.camera import B1, B2, Intrinsics, Rig, bi_axial_rig

__all__ = [
    "X_w", "Y_w", "Z_w", "x_1", "y_1", "z_1", "x_2", "y_2", "z_2",
    "psi_1", "psi_2", "a_x", "a_y", "u_0", "v_0", "Delta", "varphi", "phi",
    "WORLD", "AXES", "CAMERA_CENTRES", "TILTS", "PAPER_VALUES", "PAPER_IMAGE_SIZE_PX",
    "rot_x", "rot_y", "rot_z", "euler_xyz",
    "B1_SYM", "B2_SYM", "camera_rotation", "camera_centre",
    "camera_coordinates", "pixel", "feature", "depth",
    "trig_reduce", "is_identically_zero", "feature_difference", "previous_depth", "current_depth", "depth_aliases",
    "unit_direction", "image_direction", "angle_rate_numerator",
    "rig_from_values", "numeric_feature_difference",
]

X_w, Y_w, Z_w = sp.symbols("X_w Y_w Z_w", real=True)
x_1, y_1, z_1, x_2, y_2, z_2 = sp.symbols("x_1 y_1 z_1 x_2 y_2 z_2", real=True)
psi_1, psi_2 = sp.symbols("psi_1 psi_2", real=True)
a_x, a_y, u_0, v_0 = sp.symbols("a_x a_y u_0 v_0", real=True)
Delta = sp.Symbol("Delta", real=True)
varphi, phi = sp.symbols("varphi phi", real=True)

#: The world point (previous position ``P'_w``), shape (3, 1).
WORLD = sp.ImmutableMatrix([X_w, Y_w, Z_w])
#: World axis name -> index, for :func:`feature_difference`.
AXES = {"X": 0, "Y": 1, "Z": 2}
CAMERA_CENTRES = ((x_1, y_1, z_1), (x_2, y_2, z_2))
TILTS = (psi_1, psi_2)

#: The paper's cameras (docs/theory/cameras.md) with the optical centres of experiments/configs/paper.toml
#: (m, rad, px); a test checks these against the configuration file.
_K = Intrinsics.from_sensor((1024, 768), (4.8, 3.6), 12.0)
PAPER_VALUES: Mapping[sp.Symbol, float] = {
    a_x: _K.ax_px, a_y: _K.ay_px, u_0: _K.u0_px, v_0: _K.v0_px,
    psi_1: float(np.radians(-20.0)), psi_2: float(np.radians(60.0)),
    x_1: 0.48, y_1: -2.0, z_1: 1.02, x_2: -0.62, y_2: -0.31, z_2: 2.23,
}
PAPER_IMAGE_SIZE_PX = (_K.width_px, _K.height_px)


def rot_x(angle: sp.Expr) -> sp.ImmutableMatrix:
    """Active right-handed rotation about x (same as :func:`bvs_theory.core.geometry.Rx`)."""
    c, s = sp.cos(angle), sp.sin(angle)
    return sp.ImmutableMatrix([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(angle: sp.Expr) -> sp.ImmutableMatrix:
    """Active right-handed rotation about y (same as :func:`bvs_theory.core.geometry.Ry`)."""
    c, s = sp.cos(angle), sp.sin(angle)
    return sp.ImmutableMatrix([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(angle: sp.Expr) -> sp.ImmutableMatrix:
    """Active right-handed rotation about z (same as :func:`bvs_theory.core.geometry.Rz`)."""
    c, s = sp.cos(angle), sp.sin(angle)
    return sp.ImmutableMatrix([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def euler_xyz(psi: sp.Expr, theta: sp.Expr, phi_: sp.Expr) -> sp.ImmutableMatrix:
    """``Rx(psi) Ry(theta) Rz(phi)`` (paper eq. 4, docs/theory/conventions.md)."""
    return rot_x(psi) * rot_y(theta) * rot_z(phi_)


def _integer_matrix(a: NDArray[np.float64]) -> sp.ImmutableMatrix:
    rounded = np.rint(a)
    if not np.array_equal(rounded, a):
        raise ValueError("base rotation is not a signed permutation matrix")
    return sp.ImmutableMatrix(rounded.astype(int).tolist())


#: Camera axes at zero tilt, shared with the numeric code (columns x_c, y_c, z_c in W).
B1_SYM = _integer_matrix(np.asarray(B1))
B2_SYM = _integer_matrix(np.asarray(B2))


def camera_rotation(camera: int, tilt: sp.Expr | None = None,
                    misalignment: Sequence[sp.Expr] | None = None) -> sp.ImmutableMatrix:
    """``R_wc`` of camera 1 (``Rx(ψ1) B1``) or camera 2 (``Ry(ψ2) B2``), times ``Rx(a)Ry(b)Rz(c)``.

    Parameters
    ----------
    camera : {1, 2}
    tilt : sympy expression, optional
        Defaults to ``psi_1`` / ``psi_2``.
    misalignment : sequence of 3 expressions, optional
        Rotations about the camera's own x, y, z axes (rad), applied after the tilt.
    """
    if camera not in (1, 2):
        raise ValueError(f"camera must be 1 or 2, got {camera}")
    tilt = TILTS[camera - 1] if tilt is None else tilt
    R = rot_x(tilt) * B1_SYM if camera == 1 else rot_y(tilt) * B2_SYM
    if misalignment is not None:
        a, b, c = misalignment
        R = R * rot_x(a) * rot_y(b) * rot_z(c)
    return sp.ImmutableMatrix(R)


def camera_centre(camera: int) -> sp.ImmutableMatrix:
    """Optical centre ``t_i = (x_i, y_i, z_i)`` of camera ``i``, shape (3, 1)."""
    return sp.ImmutableMatrix(CAMERA_CENTRES[camera - 1])


def camera_coordinates(camera: int, P: sp.MatrixBase = WORLD, R: sp.MatrixBase | None = None) -> sp.ImmutableMatrix:
    """``Pc = R_wc^T (P - t)`` (paper eq. 7); shape (3, 1), expanded."""
    R = camera_rotation(camera) if R is None else R
    return sp.ImmutableMatrix((R.T * (sp.Matrix(P) - camera_centre(camera))).applyfunc(sp.expand))


def pixel(Pc: sp.MatrixBase) -> tuple[sp.Expr, sp.Expr]:
    """``(u, v) = (a_x Xc/Zc + u_0, a_y Yc/Zc + v_0)`` (paper eq. 3), px."""
    return a_x * Pc[0] / Pc[2] + u_0, a_y * Pc[1] / Pc[2] + v_0


def depth(camera: int, P: sp.MatrixBase = WORLD) -> sp.Expr:
    """``Zc`` of ``P`` in camera ``i`` (m)."""
    return camera_coordinates(camera, P)[2]


def feature(name: str, P: sp.MatrixBase = WORLD) -> sp.Expr:
    """Point feature ``u1, v1, u2`` or ``v2`` (px) of the world point ``P``."""
    if name not in ("u1", "v1", "u2", "v2"):
        raise ValueError(f"point feature must be u1, v1, u2 or v2, got {name!r}")
    u, v = pixel(camera_coordinates(int(name[1]), P))
    return u if name[0] == "u" else v


def _stepped(axis: str) -> sp.ImmutableMatrix:
    if axis not in AXES:
        raise ValueError(f"axis must be one of {', '.join(AXES)}, got {axis!r}")
    step = [0, 0, 0]
    step[AXES[axis]] = Delta
    return sp.ImmutableMatrix(WORLD + sp.Matrix(step))


def previous_depth(name: str) -> sp.Expr:
    """``Z'c`` of the feature's camera at the previous point ``P'_w`` (m)."""
    return depth(int(name[1]))


def current_depth(name: str, axis: str) -> sp.Expr:
    """``Zc`` of the feature's camera at the current point ``P'_w + Δ e_axis`` (m)."""
    return depth(int(name[1]), _stepped(axis))


def _reduce_pythagoras(num: sp.Expr, pairs: Sequence[tuple[sp.Symbol, sp.Symbol]]) -> sp.Expr:
    """Reduce a polynomial modulo ``s² + c² - 1`` for each pair ``(s, c)`` (degree < 2 in each s)."""
    gens = [g for pair in pairs for g in pair]
    poly = sp.Poly(num, *gens)
    out: dict[tuple[int, ...], object] = {}
    zero = poly.domain.zero
    for monom, coeff in poly.as_dict(native=True).items():
        expansions = [(list(monom), coeff)]
        for i in range(len(pairs)):
            k, r = divmod(monom[2 * i], 2)
            if k == 0:
                continue
            new = []
            for m, cf in expansions:  # s^(2k+r) = s^r (1 - c^2)^k
                for j in range(k + 1):
                    m2 = list(m)
                    m2[2 * i], m2[2 * i + 1] = r, m[2 * i + 1] + 2 * j
                    new.append((m2, cf * int((-1) ** j * math.comb(k, j))))
            expansions = new
        for m, cf in expansions:
            key = tuple(m)
            out[key] = out.get(key, zero) + cf
    return sp.Poly.from_dict({k: v for k, v in out.items() if v != zero}, *gens, domain=poly.domain).as_expr() \
        if any(v != zero for v in out.values()) else sp.Integer(0)


def trig_reduce(expr: sp.Expr) -> sp.Expr:
    """Canonical form of ``expr`` modulo ``sin² + cos² = 1`` for every angle in it.

    Sines and cosines of sums are expanded first; each ``sin(a)``, ``cos(a)`` becomes a
    polynomial variable and the numerator and denominator are reduced modulo
    ``s_a² + c_a² - 1`` (degree < 2 in every ``s_a``). A trigonometric rational expression
    vanishes identically iff the reduced numerator is 0.
    """
    trig = expr.atoms(sp.sin, sp.cos)
    if any(not f.args[0].is_Symbol for f in trig):
        expr = sp.expand_trig(expr)
        trig = expr.atoms(sp.sin, sp.cos)
    angles = sorted({f.args[0] for f in trig}, key=sp.default_sort_key)
    sub, back, pairs = {}, {}, []
    for i, a in enumerate(angles):
        s, c = sp.Dummy(f"s{i}"), sp.Dummy(f"c{i}")
        sub.update({sp.sin(a): s, sp.cos(a): c})
        back.update({s: sp.sin(a), c: sp.cos(a)})
        pairs.append((s, c))
    e = expr.subs(sub) if sub else expr
    rational = any(p.exp.is_negative for p in e.atoms(sp.Pow))
    num, den = sp.fraction(sp.together(e)) if rational else (e, sp.Integer(1))
    if not pairs:
        return sp.cancel(num / den)
    num, den = _reduce_pythagoras(sp.expand(num), pairs), _reduce_pythagoras(sp.expand(den), pairs)
    return (num / den).subs(back)


def is_identically_zero(expr: sp.Expr) -> bool:
    """Whether ``expr`` vanishes identically (as a rational trigonometric expression)."""
    return sp.fraction(trig_reduce(expr))[0] == 0


def _pythagoras(expr: sp.Expr) -> sp.Expr:
    for a in TILTS:
        expr = expr.subs(sp.sin(a) ** 2 + sp.cos(a) ** 2, 1)
    return expr


def depth_aliases(name: str, axis: str) -> dict[sp.Expr, sp.Symbol]:
    """Display symbols ``Z'_{ci}``, ``Z_{ci}`` for the depths before and after a move (LaTeX only)."""
    cam = name[1]
    return {previous_depth(name): sp.Symbol(f"Z'_{{c{cam}}}"), current_depth(name, axis): sp.Symbol(f"Z_{{c{cam}}}")}


@cache
def feature_difference(name: str, axis: str) -> sp.Expr:
    """Closed form of ``Δf = f(P'_w + Δ e_axis) - f(P'_w)`` (px), factored.

    Parameters
    ----------
    name : {"u1", "v1", "u2", "v2"}
    axis : {"X", "Y", "Z"}
        World axis of the translation by ``Delta`` (m).
    """
    diff = feature(name, _stepped(axis)) - feature(name)
    return sp.factor(_pythagoras(sp.factor(sp.cancel(sp.together(diff)))))


def unit_direction(polar: sp.Expr = varphi, azimuth: sp.Expr = phi, axis: str = "Z") -> sp.ImmutableMatrix:
    """Unit vector with polar angle ``polar`` from world ``axis`` (paper eq. 20).

    ``axis = "Z"``: ``(sin ϕ cos φ, sin ϕ sin φ, cos ϕ)``; ``axis = "X"`` (the paper's
    "homogeneity"): ``(cos ϕ, sin ϕ sin φ, sin ϕ cos φ)``, the azimuth measured from z toward y.
    """
    s, c = sp.sin(polar), sp.cos(polar)
    if axis == "Z":
        return sp.ImmutableMatrix([s * sp.cos(azimuth), s * sp.sin(azimuth), c])
    if axis == "X":
        return sp.ImmutableMatrix([c, s * sp.sin(azimuth), s * sp.cos(azimuth)])
    raise ValueError(f"axis must be 'Z' or 'X', got {axis!r}")


def image_direction(camera: int, n: sp.MatrixBase, P: sp.MatrixBase | None = WORLD,
                    R: sp.MatrixBase | None = None) -> tuple[sp.Expr, sp.Expr]:
    """Image direction ``(x, y)`` of a line through ``P`` with world direction ``n``.

    The image angle is ``θ = atan2(y, x)``. Perspective (``P`` given):
    ``x = a_x (Zc d_x - Xc d_z)``, ``y = a_y (Zc d_y - Yc d_z)`` with ``d = R_wc^T n`` and
    ``(Xc, Yc, Zc)`` the camera coordinates of ``P``: this is ``Zc (Zc + λ d_z) / λ`` times the
    pixel vector from ``P`` to ``P + λ n``, so for both ends in front of the camera it points the
    same way as the segment (the angle of a segment equals that of its tangent at ``P``).
    Orthographic (``P = None``): ``x = a_x d_x``, ``y = a_y d_y``.
    """
    R = camera_rotation(camera) if R is None else R
    d = R.T * sp.Matrix(n)
    if P is None:
        return a_x * d[0], a_y * d[1]
    Pc = camera_coordinates(camera, P, R)
    return a_x * (Pc[2] * d[0] - Pc[0] * d[2]), a_y * (Pc[2] * d[1] - Pc[1] * d[2])


def angle_rate_numerator(x: sp.Expr, y: sp.Expr, var: sp.Symbol) -> sp.Expr:
    """Numerator ``x y' - y x'`` of ``dθ/dvar = (x y' - y x') / (x² + y²)`` for ``θ = atan2(y, x)``."""
    return sp.expand(x * sp.diff(y, var) - y * sp.diff(x, var))


def rig_from_values(values: Mapping[sp.Symbol, float],
                    image_size_px: tuple[int, int] = PAPER_IMAGE_SIZE_PX) -> Rig:
    """A numeric :class:`~bvs_theory.vision.camera.Rig` from values of the project's symbols.

    Missing symbols take :data:`PAPER_VALUES`. Used to confirm symbolic results (and
    counterexamples) with the independent NumPy projection.
    """
    v = {**PAPER_VALUES, **values}
    if v[a_x] <= 0 or v[a_y] <= 0:
        raise ValueError("rig_from_values needs a_x, a_y > 0 (Intrinsics rejects others)")
    k = Intrinsics(float(v[a_x]), float(v[a_y]), float(v[u_0]), float(v[v_0]), *image_size_px)
    t1 = [float(v[s]) for s in CAMERA_CENTRES[0]]
    t2 = [float(v[s]) for s in CAMERA_CENTRES[1]]
    return bi_axial_rig(k, t1, t2, float(v[psi_1]), float(v[psi_2]))


def numeric_feature_difference(name: str, axis: str, values: Mapping[sp.Symbol, float]) -> float:
    """``Δf`` computed by the NumPy camera code (px) at a point given as symbol values.

    Parameters
    ----------
    name : {"u1", "v1", "u2", "v2"}
    axis : {"X", "Y", "Z"}
    values : mapping
        Values (m, rad, px) of ``Delta``, of ``X_w, Y_w, Z_w`` (default 0) and of any camera
        symbol (others default to :data:`PAPER_VALUES`).
    """
    rig = rig_from_values(values)
    camera = rig.cameras[int(name[1]) - 1]
    P0 = np.array([values.get(X_w, 0.0), values.get(Y_w, 0.0), values.get(Z_w, 0.0)], dtype=float)
    P1 = P0.copy()
    P1[AXES[axis]] += float(values[Delta])
    column = 0 if name[0] == "u" else 1
    return float(camera.project(P1)[0][column] - camera.project(P0)[0][column])
