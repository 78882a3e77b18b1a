"""Torque-level speed against the bare-loop floor.

Run: ``python benchmarks/bench_speed.py [--repeat N] [--batch 64]``. Three figures, measured
in the same process and interleaved (this machine's speed drifts by up to 50 %):

1. **bare loop**: 10 s of Puma560 RK4 at 1 kHz, 4 ``pin.aba`` per step, torque = gravity
   plus joint damping (``tau = g(q) - Kd dq``, held over the step), nothing else: the floor
   of anything that calls Pinocchio once per RK4 stage from Python;
2. **serial run**: one full 10 s DP torque-level ``simulate`` (paper_exp.toml's poses, Puma560,
   camera at 50 Hz, control and RK4 at 1 kHz, convergence stop disabled so the full 10 s
   are simulated, start-up and post-processing included): the lockstep loop's batch of one;
3. **batch, per run**: ``simulate_batch`` of ``--batch`` such runs (different noise seeds
   and start poses), time divided by the number of runs;
4. **batch floor, per run**: the bare loop's work for ``--batch`` runs in lockstep with the
   batch's own parts (:class:`~bvs_theory.arm.dynamics.BatchRK4`, one ``rneaInParallel`` for
   gravity), nothing else: no camera, law, recording or post-processing. What is left of the
   0.5x target after it is what everything else in a batch may cost.

5. **bare batched floor, per run**: the bare calls alone for ``--batch`` runs (one ``rneaInParallel``
   and 4 ``abaInParallel`` per step with the RK4 arithmetic, no event checks, no bookkeeping).

Each repetition runs bare, serial, bare, batch, floor, final, bare floor, bare and prints the times and
the ratios, each against the mean of the two bare loops around it; the last lines give the ranges and
the medians over the repetitions (targets: serial / bare <= 2.0, the batch with ``record="final"``
per run / the bare batched floor <= 1.6, on the medians). Times are CPU times of this process
(``time.process_time``): on a machine shared with other work the wall time of one run varies by 2x
from one second to the next, its CPU time much less; the wall-time ratios are printed too.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
import pinocchio as pin

from bvs_theory.arm.dynamics import BatchRK4
from bvs_theory.arm.robot import load_robot
from bvs_theory.config import DEFAULT_TORQUE_KD, Config, load_config
from bvs_theory.engine.batch import simulate, simulate_batch
from bvs_theory.experiments import CONFIGS

DURATION_S, STEP_S = 10.0, 1e-3


def bare_loop(robot, q, v, kd, *, kp=None, q_des=None, n_steps: int = round(DURATION_S / STEP_S),
              h: float = STEP_S):
    """The yardstick: plain RK4, ``tau = g(q) - Kd dq`` held over each step, 4 ``pin.aba`` per step.

    With ``kp`` and ``q_des``, ``tau = g(q) + Kp (q_des - q) - Kd dq`` (PD plus gravity: the test
    that holds this loop against :func:`bvs_theory.arm.dynamics.simulate_dynamics`). Returns q, dq.
    """
    model, data, aba, gravity = robot.model, robot.data, pin.aba, pin.computeGeneralizedGravity
    h2, h6 = 0.5 * h, h / 6.0
    for _ in range(n_steps):
        tau = gravity(model, data, q) - kd * v
        if kp is not None:
            tau += kp * (q_des - q)
        a1 = aba(model, data, q, v, tau)
        v2 = v + h2 * a1
        a2 = aba(model, data, q + h2 * v, v2, tau)
        v3 = v + h2 * a2
        a3 = aba(model, data, q + h2 * v2, v3, tau)
        v4 = v + h * a3
        a4 = aba(model, data, q + h * v3, v4, tau)
        q = q + h6 * (v + 2.0 * (v2 + v3) + v4)
        v = v + h6 * (a1 + 2.0 * (a2 + a3) + a4)
    return q, v


def batch_floor(robot, q, kd, n: int, *, n_steps: int = round(DURATION_S / STEP_S), h: float = STEP_S):
    """The bare loop for ``n`` runs in lockstep with the batch's own parts: one
    :meth:`BatchRK4.step <bvs_theory.arm.dynamics.BatchRK4.step>` (4 ``abaInParallel``) and one
    ``rneaInParallel`` (gravity) per step, ``tau = g(q) - Kd dq``; returns q, dq (nv, n)."""
    rk4 = BatchRK4(robot, 1, h)
    Q = np.asfortranarray(np.repeat(np.asarray(q, dtype=float)[:, None], n, axis=1))
    V, zeros, K = np.zeros_like(Q), np.zeros_like(Q), np.asarray(kd, dtype=float)[:, None]
    for k in range(n_steps):
        tau = pin.rneaInParallel(1, rk4.pool, Q, zeros, zeros) - K * V
        Q, V, events = rk4.step(k * h, Q, V, tau)
        assert not events, events
    return Q, V


def bare_batch_floor(robot, q, kd, n: int, *, n_steps: int = round(DURATION_S / STEP_S), h: float = STEP_S):
    """The floor: the bare calls alone for ``n`` runs in lockstep, per step one ``rneaInParallel``
    (gravity) and 4 ``abaInParallel`` on Fortran (nv, n) arrays with the RK4 arithmetic, nothing else
    (no event checks, no bookkeeping); returns q, dq (nv, n)."""
    pool, aba, rnea = pin.ModelPool(robot.model, 2), pin.abaInParallel, pin.rneaInParallel
    Q = np.asfortranarray(np.repeat(np.asarray(q, dtype=float)[:, None], n, axis=1))
    V, zeros, K = np.zeros_like(Q), np.zeros_like(Q), np.asarray(kd, dtype=float)[:, None]
    h2, h6 = 0.5 * h, h / 6.0
    for _ in range(n_steps):
        tau = rnea(1, pool, Q, zeros, zeros) - K * V
        a1 = aba(1, pool, Q, V, tau)
        v2 = V + h2 * a1
        a2 = aba(1, pool, Q + h2 * V, v2, tau)
        v3 = V + h2 * a2
        a3 = aba(1, pool, Q + h2 * v2, v3, tau)
        v4 = V + h * a3
        a4 = aba(1, pool, Q + h * v3, v4, tau)
        Q = Q + h6 * (V + 2.0 * (v2 + v3) + v4)
        V = V + h6 * (a1 + 2.0 * (a2 + a3) + a4)
    return Q, V


def puma_experiment() -> Config:
    """The paper's experiment on the Puma560: paper_exp.toml, or paper_exp_puma.toml where the
    experiment's own file has moved to the Denso VS-6556."""
    puma = CONFIGS / "paper_exp_puma.toml"
    return load_config(puma if puma.exists() else CONFIGS / "paper_exp.toml")


def torque_config() -> Config:
    """The experiment at the torque level: 10 s, control and RK4 at 1 kHz, camera 50 Hz, no convergence stop."""
    cfg = puma_experiment()
    assert cfg.robot.model == "puma560", cfg.robot.model
    cfg = cfg.with_controller(level="torque", rate_hz=1000.0, dt_s=STEP_S, hold_s=1e9)
    return dataclasses.replace(cfg, scenario=dataclasses.replace(cfg.scenario, duration_s=DURATION_S),
                               sensing=dataclasses.replace(cfg.sensing, frame_rate_hz=50.0))


def batch_configs(base: Config, n: int) -> list[Config]:
    """``n`` variants of ``base``: noise seed k, start pose shifted by up to 10 mm."""
    rng = np.random.default_rng(0)
    out = []
    for k in range(n):
        start = np.add(base.scenario.initial_pose, np.r_[rng.uniform(-10, 10, 3), 0, 0, 0])
        out.append(dataclasses.replace(base, scenario=dataclasses.replace(base.scenario, initial_pose=tuple(start)),
                                       sensing=dataclasses.replace(base.sensing, seed=k)))
    return out


def _timed(fn, *args):
    """(CPU s, wall s, result) of ``fn(*args)``."""
    c0, w0 = time.process_time(), time.perf_counter()
    out = fn(*args)
    return time.process_time() - c0, time.perf_counter() - w0, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5,
                        help="repetitions (each: bare, serial, bare, batch, floor, bare)")
    parser.add_argument("--batch", type=int, default=64, help="runs per batch")
    args = parser.parse_args()

    robot = load_robot("puma560")
    q0, kd = robot.named_poses["qn"].copy(), np.array(DEFAULT_TORQUE_KD)
    cfg = torque_config()
    configs = batch_configs(cfg, args.batch)
    simulate(cfg)  # warm-up: imports, caches
    simulate_batch(configs[:2])

    def bare():
        return _timed(bare_loop, robot, q0, np.zeros(6), kd)[:2]

    n = len(configs)
    header = ("bare s", "serial s", "batch/run s", "floor/run s", "serial/bare", "batch/bare", "floor/bare",
              "wall: serial/bare", "batch/bare", "final/run s", "bare floor s", "batch/bfloor", "final/bfloor")
    print(" ".join(f"{h:>12}" for h in header))
    rows = []
    before = bare()
    for _ in range(args.repeat):
        serial_cpu, serial_wall, res = _timed(simulate, cfg)
        middle = bare()
        batch_cpu, batch_wall, results = _timed(simulate_batch, configs)
        floor_cpu = _timed(batch_floor, robot, q0, kd, n)[0]
        final_cpu = _timed(lambda c: simulate_batch(c, record="final"), configs)[0]
        bare_floor_cpu = _timed(bare_batch_floor, robot, q0, kd, n)[0]
        after = bare()
        assert res.status == "timeout" and res.t_s.size == round(DURATION_S / STEP_S) + 1, res.status
        assert all(r.t_s.size == res.t_s.size for r in results), [r.status for r in results]
        bare_1, bare_2 = np.mean([before, middle], axis=0), np.mean([middle, after], axis=0)  # (CPU, wall)
        rows.append((bare_1[0], serial_cpu, batch_cpu / n, floor_cpu / n, serial_cpu / bare_1[0],
                     batch_cpu / n / bare_2[0], floor_cpu / n / bare_2[0], serial_wall / bare_1[1],
                     batch_wall / n / bare_2[1], final_cpu / n, bare_floor_cpu / n, batch_cpu / bare_floor_cpu,
                     final_cpu / bare_floor_cpu))
        print(" ".join(f"{x:12.3f}" for x in rows[-1]))
        before = after
    a = np.array(rows)

    def span(col: int, digits: int = 2) -> str:
        return f"{a[:, col].min():.{digits}f}-{a[:, col].max():.{digits}f}"

    print(f"CPU time: bare loop {span(0, 3)} s ({DURATION_S / a[:, 0].max():.0f}-{DURATION_S / a[:, 0].min():.0f}x "
          f"real time); serial run {span(1, 3)} s; batch of {n}: {a[:, 2].min() * 1e3:.0f}-{a[:, 2].max() * 1e3:.0f} "
          f"ms per run; batch floor {a[:, 3].min() * 1e3:.0f}-{a[:, 3].max() * 1e3:.0f} ms per run")
    print(f"serial / bare {span(4)} (wall {span(7)}); batch per run / bare {span(5, 3)} (wall {span(8, 3)}); "
          f"batch floor / bare {span(6, 3)}; batch of {n} per run / the bare calls' floor {span(11)} "
          f"(record='series'), {span(12)} (record='final'); bare floor "
          f"{a[:, 10].min() * 1e3:.0f}-{a[:, 10].max() * 1e3:.0f} ms per run")
    mid = np.median(a, axis=0)
    print(f"medians over {args.repeat} interleaved repetitions: serial / bare {mid[4]:.2f} (target <= 2.0); batch of "
          f"{n} per run / the bare calls' floor {mid[11]:.2f} (record='series'), {mid[12]:.2f} (record='final', "
          f"target <= 1.6); bare loop {mid[0]:.3f} s, serial run {mid[1]:.3f} s")


if __name__ == "__main__":
    main()
