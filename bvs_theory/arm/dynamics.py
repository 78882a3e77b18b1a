"""Closed-loop simulation core: sampled controller, zero-order-hold torque, arm dynamics.

A controller ``controller(t, q, dq) -> tau`` is sampled every ``control_period_s`` (T); its
torque is held constant (zero-order hold) on ``[t_k, t_k + T)`` while the arm
``M(q) ddq + C(q, dq) dq + g(q) = tau + tau_friction(dq)`` is integrated by

* ``method="rk4"``: classical fixed-step Runge-Kutta, step ``dt_s`` (an integer divisor of T);
* any :func:`scipy.integrate.solve_ivp` method (``"RK45"``, ``"DOP853"``, ``"Radau"``, ...),
  adaptive, restarted at each sample (the torque jump is never straddled).

Configurations with ``nq != nv`` (continuous joints stored as cos/sin) are advanced with
:func:`pinocchio.integrate` (RK4 stages taken in the tangent space at the step start; for
``solve_ivp`` the state is the tangent offset from the sample's configuration). This is exact
for the joints of serial arms (R^n x SO(2)^k is abelian); free-flyer / spherical joints are
not supported.

Events stop the run cleanly, with the partial results: non-finite state or ``|dq|`` above
``max_speed_rad_s`` (``"diverged"``), a bounded coordinate leaving ``[lower, upper]``
(``"joint_limit"``, checked after every RK4 step, located by an event function with
``solve_ivp``), and ``stop(t, q, dq) -> str | None`` called at every sample
(``"stopped:<reason>"``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from operator import le
from typing import Protocol

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from bvs_theory.arm.robot import Robot

__all__ = ["BatchRK4", "ColumnStepper", "Controller", "DynamicsResult", "SerialColumns", "StepEvent",
           "StopCondition", "column_stepper", "pd_gravity_controller", "simulate_dynamics"]

Array = NDArray[np.float64]
#: ``controller(t_s, q (nq,), dq (nv,)) -> tau (nv,) N m``, called once per control sample.
Controller = Callable[[float, Array, Array], ArrayLike]
#: ``stop(t_s, q, dq) -> reason or None``, called at every sample before the controller.
StopCondition = Callable[[float, Array, Array], "str | None"]


@dataclass(frozen=True, eq=False, kw_only=True)
class DynamicsResult:
    """Samples of a closed-loop run.

    Attributes
    ----------
    t : (K,) s, the control samples ``k T`` (plus, after an event, the event time last).
    q : (K, nq) configurations.   dq : (K, nv) joint rates, rad/s.
    tau : (K, nv) N m, the torque held on ``[t[k], t[k+1])``; the last row, which has no
        interval after it, repeats the torque acting at the end (zeros if none was applied).
    status : ``"completed"``, ``"stopped:<reason>"``, ``"joint_limit"`` or ``"diverged"``.
    message : human-readable detail.   n_rhs : forward-dynamics evaluations.
    wall_time_s : wall-clock duration of the run.

    Built by keyword only (``DynamicsResult(t=..., q=..., ...)``).
    """

    t: Array
    q: Array
    dq: Array
    tau: Array
    status: str
    message: str
    n_rhs: int
    wall_time_s: float

    @property
    def ok(self) -> bool:
        """True unless the run diverged or hit a joint limit."""
        return self.status == "completed" or self.status.startswith("stopped:")


def pd_gravity_controller(robot: Robot, q_des: ArrayLike, Kp: ArrayLike, Kd: ArrayLike) -> Controller:
    """``tau = g(q) + Kp (q_des - q) - Kd dq``, diagonal gains (scalars or (nv,)).

    ``q_des - q`` is :func:`pinocchio.difference` when ``nq != nv``. Uses ``robot.data``.
    """
    model, data = robot.model, robot.data
    qd = np.asarray(q_des, dtype=float).copy()
    kp = np.broadcast_to(np.asarray(Kp, dtype=float), (robot.nv,)).copy()
    kd = np.broadcast_to(np.asarray(Kd, dtype=float), (robot.nv,)).copy()
    gravity, difference = pin.computeGeneralizedGravity, pin.difference
    if robot.nq == robot.nv:
        def controller(t: float, q: Array, dq: Array) -> Array:
            return gravity(model, data, q) + kp * (qd - q) - kd * dq
    else:
        def controller(t: float, q: Array, dq: Array) -> Array:
            return gravity(model, data, q) + kp * difference(model, q, qd) - kd * dq
    return controller


class StepEvent(Exception):
    """What ends a run inside a step: ``status`` (``"diverged"`` or ``"joint_limit"``), ``message``, and the
    failing state: time ``t`` s, ``q`` (nq,), ``dq`` (nv,) rad/s; ``n_rhs`` the forward-dynamics calls of the
    step up to it."""

    def __init__(self, status: str, message: str, t: float, q: Array, dq: Array) -> None:
        super().__init__(message)
        self.status, self.message, self.t, self.q, self.dq = status, message, t, q, dq
        self.n_rhs = 0


def _check(t: float, q: Array, dq: Array, lo: list[float], hi: list[float], vmax2: float,
           limits: bool) -> None:
    """Raise :class:`StepEvent` on divergence or a limit violation (Python floats: fastest here)."""
    ql = q.tolist()
    if dq.dot(dq) <= vmax2 and math.isfinite(sum(ql)) and (not limits or (all(map(le, lo, ql))
                                                                          and all(map(le, ql, hi)))):
        return  # the common case, in as few calls as possible
    if not (float(dq @ dq) <= vmax2 and math.isfinite(sum(ql))):
        raise StepEvent("diverged", f"non-finite or runaway state at t = {t:.6g} s", t, q, dq)
    # Finite and not runaway, so (the fast path failed) limits are checked and one is violated.
    bad = [i for i, (y, a, b) in enumerate(zip(ql, lo, hi, strict=True)) if not a <= y <= b]
    raise StepEvent("joint_limit", f"q[{bad}] = {[round(ql[i], 4) for i in bad]} outside the "
                 f"limits at t = {t:.6g} s", t, q, dq)


def simulate_dynamics(robot: Robot, q0: ArrayLike, dq0: ArrayLike, controller: Controller, *,
                      control_period_s: float, duration_s: float, method: str = "rk4",
                      dt_s: float = 1e-3, stop: StopCondition | None = None, rtol: float = 1e-8,
                      atol: float = 1e-10, check_limits: bool = True,
                      max_speed_rad_s: float = 1e3, progress: bool = False) -> DynamicsResult:
    """Simulate the arm under a sampled controller with zero-order-hold torque.

    Parameters
    ----------
    robot : Robot (its ``friction``, if any, is added to the torque; ``robot.data`` is used).
    q0 : (nq,) initial configuration.   dq0 : (nv,) initial joint rates, rad/s.
    controller : ``controller(t, q, dq) -> tau (nv,)`` N m, called once per sample.
    control_period_s : T, s.   duration_s : multiple of T, s.
    method : ``"rk4"`` (fixed step ``dt_s``, T / dt_s must be an integer) or a
        :func:`scipy.integrate.solve_ivp` method name (``rtol``, ``atol``).
    stop : optional ``stop(t, q, dq) -> str | None``; a string ends the run.
    check_limits : raise the ``"joint_limit"`` event when a bounded coordinate leaves its range.
    max_speed_rad_s : ``|dq|`` above it counts as divergence.   progress : tqdm bar.

    Returns
    -------
    DynamicsResult
    """
    T = float(control_period_s)
    n_samples = round(duration_s / T)
    if T <= 0 or n_samples < 1 or abs(n_samples * T - duration_s) > 1e-9 * max(1.0, duration_s):
        raise ValueError(f"duration_s = {duration_s} must be a positive multiple of control_period_s = {T}")
    nv = robot.nv
    q, dq = np.array(q0, dtype=float), np.array(dq0, dtype=float)
    if q.shape != (robot.nq,) or dq.shape != (nv,):
        raise ValueError(f"q0 must have shape ({robot.nq},) and dq0 ({nv},), got {q.shape}, {dq.shape}")
    if check_limits and not robot.within_limits(q):
        raise ValueError(f"q0 is outside the joint limits of {robot.name}")
    if method == "rk4":
        n_sub = round(T / dt_s)
        if n_sub < 1 or abs(n_sub * dt_s - T) > 1e-9 * T:
            raise ValueError(f"dt_s = {dt_s} must divide control_period_s = {T} an integer number of times")
        step = _rk4_stepper(robot, n_sub, T / n_sub, check_limits, max_speed_rad_s**2)
    else:
        step = _ivp_stepper(robot, T, method, rtol, atol, check_limits, max_speed_rad_s**2)
    ts = np.arange(n_samples + 1) * T
    Q, V, U = np.empty((n_samples + 2, robot.nq)), np.empty((n_samples + 2, nv)), np.zeros((n_samples + 2, nv))
    tau = np.zeros(nv)
    status, message, n_rhs, k = "completed", f"{n_samples} samples of {T:g} s", 0, 0
    wall = time.perf_counter()
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=n_samples, desc=f"simulate {robot.name}", unit="sample")
    try:
        for k in range(n_samples + 1):
            Q[k], V[k], t = q, dq, k * T
            reason = stop(t, q, dq) if stop is not None else None
            if reason is not None:
                status, message = f"stopped:{reason}", f"stop condition at t = {t:.6g} s: {reason}"
                break
            if k == n_samples:
                break
            tau = np.asarray(controller(t, q, dq), dtype=float)
            if k == 0 and tau.shape != (nv,):
                raise ValueError(f"controller returned shape {tau.shape}, expected ({nv},)")
            U[k] = tau
            q, dq, n = step(t, q, dq, tau)
            n_rhs += n
            if bar is not None:
                bar.update()
    except StepEvent as ev:
        status, message, k = ev.status, ev.message, k + 1
        n_rhs += ev.n_rhs
        Q[k], V[k], ts = ev.q, ev.dq, np.append(ts[:k], ev.t)
    finally:
        if bar is not None:
            bar.close()
    U[k] = tau
    return DynamicsResult(t=ts[:k + 1].copy(), q=Q[:k + 1].copy(), dq=V[:k + 1].copy(), tau=U[:k + 1].copy(),
                          status=status, message=message, n_rhs=n_rhs, wall_time_s=time.perf_counter() - wall)


Stepper = Callable[[float, Array, Array, Array], tuple[Array, Array, int]]


def _rk4_tableau(h: float) -> tuple[Array, Array, Array, Array]:
    """Classical RK4 as products with the rows (q, v, a1, a2, a3, a4): stages 2-4 and the update.

    Each matrix (2, 6) gives ``(q_i, v_i)`` of a stage (or the step's result) from the rows.
    """
    h2, h6, hh = 0.5 * h, h / 6.0, h * h
    S2 = np.array([[1, h2, 0, 0, 0, 0], [0, 1, h2, 0, 0, 0]])  # q + h2 v, v + h2 a1
    S3 = np.array([[1, h2, h2 * h2, 0, 0, 0], [0, 1, 0, h2, 0, 0]])  # q + h2 v2, v + h2 a2
    S4 = np.array([[1, h, 0, h * h2, 0, 0], [0, 1, 0, 0, h, 0]])  # q + h v3, v + h a3
    SF = np.array([[1, h, hh / 6, hh / 6, hh / 6, 0], [0, 1, h6, 2 * h6, 2 * h6, h6]])
    return S2, S3, S4, SF


class BatchRK4:
    """The RK4 of :func:`simulate_dynamics` for N runs of one arm in lockstep (a :class:`ColumnStepper`).

    One RK4 stage of all runs is one ``pinocchio.abaInParallel`` call; states are (nv, N)
    arrays (column i = run i; Fortran order, as Pinocchio's batched calls take them). The
    tableau is the serial stepper's (:func:`_rk4_tableau`) and the events are those of :func:`_check`,
    checked after every step, so that each run follows its serial trajectory. Arms with ``nq == nv``
    and no friction only (the others: :class:`SerialColumns`). ``pool``: the arm's ``pin.ModelPool``,
    the batched calls' scratch space.

    Parameters
    ----------
    robot : Robot
    n_sub : RK4 steps per control period.   h : step, s.
    max_speed_rad_s : ``|dq|`` above it counts as divergence (as in :func:`simulate_dynamics`).
    """

    def __init__(self, robot: Robot, n_sub: int, h: float, max_speed_rad_s: float = 1e3) -> None:
        if robot.nq != robot.nv or robot.friction is not None:
            raise ValueError(f"batched RK4 needs nq == nv and no friction; {robot.name} has nq = {robot.nq}, "
                             f"nv = {robot.nv}, friction {'on' if robot.friction is not None else 'off'}")
        self.robot, self.n_sub, self.h = robot, n_sub, h
        self.pool = pin.ModelPool(robot.model, 2)  # one pin.Data per worker thread: this batch's scratch space
        self._zeros, self._g = np.zeros((robot.nv, 0), order="F"), np.zeros((robot.nv, 0), order="F")
        self._tableau = _rk4_tableau(h)
        self._lo, self._hi = robot.lower[:, None], robot.upper[:, None]
        self._lo_l, self._hi_l, self._vmax2 = robot.lower.tolist(), robot.upper.tolist(), max_speed_rad_s**2
        # The stage rows q, v, a1..a4 of the current batch size, twice: a step's result is written into the
        # other's rows q, v, where the next step starts (the state is never copied in). Zeros, not np.empty: a
        # stage product multiplies the rows not yet computed by 0, and 0 * (NaN garbage) would be NaN. Kept
        # from step to step: every row a product reads with a non-zero weight is written first in the same step.
        self._W = (np.zeros((6, 0, robot.nv)), np.zeros((6, 0, robot.nv)))
        self._state: tuple[Array, Array, int] | None = None  # the last result (q, v) and the buffer holding it
        # With finite limits, q within them is finite: the finiteness test is then implied.
        self._finite_limits = bool(np.isfinite(robot.lower).all() and np.isfinite(robot.upper).all())

    def _all_fine(self, q: Array, v: Array) -> bool:
        """Whether no column diverged or left its limits (the common case, in few NumPy calls, ufunc
        reductions without NumPy's Python wrappers; the columns are judged one by one only when it fails)."""
        return bool(np.maximum.reduce(np.add.reduce(v * v, axis=0)) <= self._vmax2
                    and np.minimum.reduce(np.minimum(q - self._lo, self._hi - q), axis=None) >= 0.0
                    and (self._finite_limits or np.isfinite(q.sum(axis=0)).all()))

    def gravity(self, q: Array) -> Array:
        """``g(q)`` (nv, N) N m of the columns of ``q`` (nv, N): one ``rneaInParallel`` call (zero rates and
        accelerations) into the stepper's buffer, valid until the next call."""
        n = q.shape[1]
        if self._g.shape[1] != n:
            self._zeros, self._g = np.zeros((q.shape[0], n), order="F"), np.empty((q.shape[0], n), order="F")
        pin.rneaInParallel(1, self.pool, q, self._zeros, self._zeros, self._g)
        return self._g

    def step(self, t: float, q: Array, v: Array, tau: Array) -> tuple[Array, Array, dict[int, StepEvent]]:
        """Advance all columns over one control period with ``tau`` (nv, N) held.

        Returns the new ``q``, ``v`` (nv, N) and the events, by column: a column whose run
        diverged or left its joint limits after a step keeps its state from before the period
        (finite, so the others' arithmetic stays clean); its event holds the failing state.
        ``q`` and ``v`` are views of the stepper's buffers, valid until the next call (which takes
        them without copying): copy what must outlive it.
        """
        n, nv = q.shape[1], q.shape[0]
        if self._W[0].shape[1] != n:
            self._W, self._state = (np.zeros((6, n, nv)), np.zeros((6, n, nv))), None
        aba, pool = pin.abaInParallel, self.pool
        S2, S3, S4, SF = self._tableau
        tau = np.asfortranarray(tau)
        events: dict[int, StepEvent] = {}
        # The state to fall back on: with several RK4 steps per period, the buffer q, v are in is written again.
        q0, v0 = (q, v) if self.n_sub == 1 else (q.copy(), v.copy())
        state = self._state
        now = state[2] if state is not None and state[0] is q and state[1] is v else 0  # the buffer q, v are in
        for i in range(self.n_sub):
            W, after = self._W[now], self._W[1 - now]  # W[i].T is an (nv, n) Fortran array
            flat = W.reshape(6, -1)
            if state is None or not (q is state[0] and v is state[1]):
                W[0], W[1] = q.T, v.T
            aba(1, pool, q, v, tau, W[2].T)
            for S, row in ((S2, 3), (S3, 4), (S4, 5)):
                x = (S @ flat).reshape(2, n, nv)
                aba(1, pool, x[0].T, x[1].T, tau, W[row].T)
            np.matmul(SF, flat, out=after[:2].reshape(2, -1))
            q, v = after[0].T, after[1].T
            state, now = (q, v, 1 - now), 1 - now
            if not self._all_fine(q, v):  # the columns judged one by one
                bad = ~(np.add.reduce(v * v, axis=0) <= self._vmax2) | ~np.isfinite(q.sum(axis=0))
                bad |= np.any((q < self._lo) | (q > self._hi), axis=0)
                for col in np.flatnonzero(bad):
                    try:
                        _check(t + (i + 1) * self.h, q[:, col], v[:, col], self._lo_l, self._hi_l, self._vmax2,
                               True)
                    except StepEvent as ev:
                        events.setdefault(int(col), ev)
            if events:
                cols = list(events)
                q, v = q.copy(), v.copy()
                q[:, cols], v[:, cols] = q0[:, cols], v0[:, cols]
        self._state = state if state is not None and state[0] is q and state[1] is v else None
        return q, v, events


def _rk4_stepper(robot: Robot, n_sub: int, h: float, limits: bool, vmax2: float) -> Stepper:
    """Classical RK4 on (q, dq) with the torque ``tau`` held; the hot path of the simulator.

    The stages and the update are :func:`_rk4_tableau`'s products with the rows (q, v, a1..a4), as in
    :class:`BatchRK4`. On a plain-vector arm the q row is q itself; with ``nq != nv`` it is zero, the
    products give the tangent offsets from q, and each stage's configuration is ``pin.integrate(q, offset)``.
    Friction, if any, is added to ``tau`` at each stage's rates.
    """
    model, data, aba, integ = robot.model, robot.data, pin.aba, pin.integrate
    lo, hi = robot.lower.tolist(), robot.upper.tolist()
    fr, lie = robot.friction, robot.nq != robot.nv
    # Rows of W: q (or 0), v, a1..a4. Each RK4 stage (q_i, v_i) and the update are one 2 x 6
    # product with W (fewer NumPy calls than elementwise updates: this is the hot loop).
    W = np.zeros((6, robot.nv))  # zeros: 0 * (NaN garbage) in a stage product is NaN
    # The products as bound ndarray.dot methods: np.dot dispatches through Python first.
    S2, S3, S4, SF = (S.dot for S in _rk4_tableau(h))
    X2, X3, X4 = np.empty((2, robot.nv)), np.empty((2, robot.nv)), np.empty((2, robot.nv))  # stages 2-4
    (q2, v2), (q3, v3), (q4, v4) = X2, X3, X4  # views: each product below refills them in place
    if fr is None:
        def acc(q: Array, v: Array, tau: Array) -> Array:
            return aba(model, data, q, v, tau)
    else:
        def acc(q: Array, v: Array, tau: Array) -> Array:
            return aba(model, data, q, v, tau + fr.torque(v))
    if lie:
        def at(q: Array, offset: Array) -> Array:
            return integ(model, q, offset)
    else:
        def at(q: Array, row: Array) -> Array:
            return row

    def step(t: float, q: Array, v: Array, tau: Array) -> tuple[Array, Array, int]:
        for i in range(n_sub):
            W[0], W[1] = (0.0 if lie else q), v
            W[2] = acc(q, v, tau)
            S2(W, out=X2)
            W[3] = acc(at(q, q2), v2, tau)
            S3(W, out=X3)
            W[4] = acc(at(q, q3), v3, tau)
            S4(W, out=X4)
            W[5] = acc(at(q, q4), v4, tau)
            x = SF(W)  # a new array: the caller keeps q and v
            q, v = at(q, x[0]), x[1]
            try:
                _check(t + (i + 1) * h, q, v, lo, hi, vmax2, limits)
            except StepEvent as ev:
                ev.n_rhs = 4 * (i + 1)
                raise
        return q, v, 4 * n_sub

    return step


def _ivp_stepper(robot: Robot, T: float, method: str, rtol: float, atol: float, limits: bool,
                 vmax2: float) -> Stepper:
    model, data, aba, nv = robot.model, robot.data, pin.aba, robot.nv
    lo, hi, fr, lie = robot.lower, robot.upper, robot.friction, robot.nq != robot.nv
    lo_l, hi_l = lo.tolist(), hi.tolist()
    bounded = np.isfinite(lo) | np.isfinite(hi)
    state: dict[str, Array] = {}
    count = [0]

    def config(x: Array) -> Array:
        return pin.integrate(model, state["q0"], x[:nv]) if lie else x[:nv]

    def rhs(t: float, x: Array) -> Array:
        count[0] += 1
        v = x[nv:]
        tau = state["tau"] if fr is None else state["tau"] + fr.torque(v)
        a = aba(model, data, config(x), v, tau)
        if not (float(v @ v) <= vmax2 and math.isfinite(float(a @ a))):  # stop solve_ivp at once
            raise StepEvent("diverged", f"non-finite or runaway state at t = {t:.6g} s", t, config(x), v.copy())
        return np.concatenate((v, a))

    def limit_event(t: float, x: Array) -> float:
        q = config(x)[bounded]
        return float(min(np.min(q - lo[bounded]), np.min(hi[bounded] - q)))

    limit_event.terminal = True  # type: ignore[attr-defined]
    limit_event.direction = -1  # type: ignore[attr-defined]
    events = [limit_event] if limits and bounded.any() else None
    from scipy.integrate import solve_ivp  # here: importing it costs ~1 s, and RK4 runs never need it

    def step(t: float, q: Array, v: Array, tau: Array) -> tuple[Array, Array, int]:
        state["q0"], state["tau"], count[0] = q, tau, 0
        x0 = np.concatenate((np.zeros(nv) if lie else q, v))
        try:
            with np.errstate(all="ignore"):
                sol = solve_ivp(rhs, (t, t + T), x0, method=method, rtol=rtol, atol=atol, events=events)
        except StepEvent as ev:
            ev.n_rhs = count[0]
            raise
        x, t_end = sol.y[:, -1], float(sol.t[-1])
        if sol.status == 1:
            x, t_end = sol.y_events[0][0], float(sol.t_events[0][0])
        qn, vn = config(x).copy(), x[nv:].copy()
        try:
            if sol.status == -1:
                raise StepEvent("diverged", f"solve_ivp failed at t = {t_end:.6g} s: {sol.message}", t_end, qn, vn)
            _check(t_end, qn, vn, lo_l, hi_l, vmax2, False)
            if sol.status == 1:
                raise StepEvent("joint_limit", f"a joint reached its limit at t = {t_end:.6g} s", t_end, qn, vn)
        except StepEvent as ev:
            ev.n_rhs = count[0]
            raise
        return qn, vn, count[0]

    return step


class ColumnStepper(Protocol):
    """What the lockstep torque loop advances its runs with: the state of N runs as columns, and the
    gravity torques of the law, computed the way that pays for the batch's size."""

    def gravity(self, q: Array) -> Array:
        """``g(q)`` (nv, N) N m of the columns of ``q`` (nq, N); valid until the next call."""
        ...

    def step(self, t: float, q: Array, v: Array, tau: Array) -> tuple[Array, Array, dict[int, StepEvent]]:
        """Advance the columns of ``q`` (nq, N), ``v`` (nv, N) rad/s over one control period from ``t`` s
        with ``tau`` (nv, N) N m held: the new ``q``, ``v`` (Fortran order) and the events by column (a
        column with an event keeps its state from before the period; the event holds the failing state)."""
        ...


class SerialColumns:
    """A :class:`ColumnStepper` that advances each column with :func:`simulate_dynamics`'s serial stepper:
    the RK4 of :func:`_rk4_stepper` (any arm: ``nq != nv``, friction) or a
    :func:`scipy.integrate.solve_ivp` method (:func:`_ivp_stepper`), one column after the other.

    Parameters
    ----------
    robot : Robot (``robot.data`` is used, as by :func:`simulate_dynamics`).
    period_s : the control period T, s.
    method : ``"rk4"`` (``n_sub`` steps of ``T / n_sub``) or a ``solve_ivp`` method name (``rtol``, ``atol``).
    n_sub : RK4 steps per control period.
    max_speed_rad_s : ``|dq|`` above it counts as divergence.
    """

    def __init__(self, robot: Robot, period_s: float, method: str = "rk4", *, n_sub: int = 1, rtol: float = 1e-8,
                 atol: float = 1e-10, max_speed_rad_s: float = 1e3) -> None:
        self.robot = robot
        vmax2 = max_speed_rad_s**2
        self._step = (_rk4_stepper(robot, n_sub, period_s / n_sub, True, vmax2) if method == "rk4"
                      else _ivp_stepper(robot, period_s, method, rtol, atol, True, vmax2))
        self._g = np.zeros((robot.nv, 0), order="F")

    def gravity(self, q: Array) -> Array:
        """``g(q)`` (nv, N) N m, Pinocchio's ``computeGeneralizedGravity`` per column (``robot.data``), into the
        stepper's buffer, valid until the next call."""
        n = q.shape[1]
        if self._g.shape[1] != n:
            self._g = np.empty((self.robot.nv, n), order="F")
        model, data, gravity = self.robot.model, self.robot.data, pin.computeGeneralizedGravity
        for col in range(n):
            self._g[:, col] = gravity(model, data, q[:, col])
        return self._g

    def step(self, t: float, q: Array, v: Array, tau: Array) -> tuple[Array, Array, dict[int, StepEvent]]:
        """:meth:`ColumnStepper.step`, column by column."""
        if q.shape[1] == 1:  # one run (simulate): no copies
            try:
                q1, v1, _ = self._step(t, q[:, 0], v[:, 0], np.ascontiguousarray(tau[:, 0]))
            except StepEvent as ev:
                return q, v, {0: ev}
            return q1[:, None], v1[:, None], {}
        q_new, v_new = np.empty(q.shape, order="F"), np.empty(v.shape, order="F")
        tau = np.asfortranarray(tau)
        events: dict[int, StepEvent] = {}
        one = self._step
        for col in range(q.shape[1]):
            try:
                q_new[:, col], v_new[:, col], _ = one(t, q[:, col], v[:, col], tau[:, col])
            except StepEvent as ev:
                events[col] = ev
                q_new[:, col], v_new[:, col] = q[:, col], v[:, col]
        return q_new, v_new, events


def column_stepper(robot: Robot, period_s: float, n_runs: int, *, method: str = "rk4", dt_s: float = 1e-3
                   ) -> BatchRK4 | SerialColumns:
    """The stepper of ``n_runs`` runs of ``robot`` in lockstep: :class:`BatchRK4` where it applies and pays
    (RK4, ``nq == nv``, no friction, more than one run: a batched call costs about two serial ones),
    else :class:`SerialColumns` (one run, another arm or integrator).

    ``dt_s`` (s) must divide ``period_s`` (s) an integer number of times (RK4 only).
    """
    n_sub = round(period_s / dt_s) if method == "rk4" else 1
    if method == "rk4" and (n_sub < 1 or abs(n_sub * dt_s - period_s) > 1e-9 * period_s):
        raise ValueError(f"dt_s = {dt_s} must divide control_period_s = {period_s} an integer number of times")
    if method == "rk4" and n_runs > 1 and robot.nq == robot.nv and robot.friction is None:
        return BatchRK4(robot, n_sub, period_s / n_sub)
    return SerialColumns(robot, period_s, method, n_sub=n_sub)
