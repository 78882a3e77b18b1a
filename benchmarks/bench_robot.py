"""Benchmarks of bvs_theory.arm.robot and bvs_theory.arm.dynamics.

Run: ``python benchmarks/bench_robot.py [--repeat N]``. Prints the time per call of the
Pinocchio primitives, of the ODE right-hand side (PD-plus-gravity controller + ABA), the wall
time and real-time factor of 5 s of Puma560 PD-plus-gravity control at 1 kHz (RK4 and
adaptive solve_ivp), the energy drift of a torque-free fall, inverse-kinematics timings and
the agreement with the Robotics Toolbox reference values. Targets: RHS < 10 us,
RK4 run < 0.2 s (25x real time).
"""

from __future__ import annotations

import argparse
import json
import time
import timeit
from pathlib import Path

import numpy as np
import pinocchio as pin

from bvs_theory.arm.dynamics import pd_gravity_controller, simulate_dynamics
from bvs_theory.arm.ik import IKError, inverse_kinematics
from bvs_theory.arm.robot import load_robot
from bvs_theory.core.geometry import pose_mm_deg_to_position_rotation

REF = Path(__file__).resolve().parents[1] / "tests" / "data" / "puma560_rtb_reference.json"
PAPER_POSES = {"sim_initial": (242.8, -439.6, 368.7, 46.9, 36.0, 0.0),
               "sim_desired": (680.3, -114.1, 269.5, 46.9, 89.2, 52.2),
               "exp_initial": (257.7, -190.3, 406.0, -68.3, 35.3, 166.4),
               "exp_desired": (333.4, -275.7, 408.6, -91.8, 35.5, 175.0)}


def per_call_us(stmt, namespace: dict, number: int = 5000, repeat: int = 7) -> float:
    """Best of ``repeat`` timings, microseconds per call."""
    return min(timeit.repeat(stmt, globals=namespace, number=number, repeat=repeat)) / number * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7, help="repetitions of the 5 s runs")
    args = parser.parse_args()

    robot = load_robot("puma560")
    model, data = robot.model, robot.data
    rng = np.random.default_rng(0)
    q, dq, tau = robot.random_configuration(rng), rng.normal(size=6), rng.normal(size=6)
    ctrl = pd_gravity_controller(robot, robot.named_poses["qr"], 100.0, 20.0)
    ns = {"pin": pin, "m": model, "d": data, "q": q, "v": dq, "tau": tau, "ctrl": ctrl,
          "fid": robot.tool_frame_id, "LWA": pin.LOCAL_WORLD_ALIGNED, "aba": pin.aba}
    print("== Pinocchio from Python, Puma560 (us per call, best of 7)")
    for label, stmt in [("aba", "pin.aba(m, d, q, v, tau)"), ("rnea", "pin.rnea(m, d, q, v, tau)"),
                        ("crba", "pin.crba(m, d, q)"), ("gravity", "pin.computeGeneralizedGravity(m, d, q)"),
                        ("coriolis matrix", "pin.computeCoriolisMatrix(m, d, q, v)"),
                        ("frame jacobian", "pin.computeFrameJacobian(m, d, q, fid, LWA)"),
                        ("PD+g controller", "ctrl(0.0, q, v)"),
                        ("RHS = controller + aba", "aba(m, d, q, v, ctrl(0.0, q, v))")]:
        print(f"  {label:24s} {per_call_us(stmt, ns):7.2f}")

    print("== 5 s of PD-plus-gravity control, qn -> qr, control at 1 kHz")
    q0 = robot.named_poses["qn"]
    for method, kw in [("rk4", {"dt_s": 1e-3}), ("RK45", {}), ("DOP853", {})]:
        walls = []
        for _ in range(args.repeat if method == "rk4" else 1):
            res = simulate_dynamics(robot, q0, np.zeros(6), ctrl, control_period_s=1e-3, duration_s=5.0,
                                    method=method, **kw)
            walls.append(res.wall_time_s)
        w = np.array(walls)
        print(f"  {method:7s} status={res.status:9s} wall min {w.min():.3f} s, median {np.median(w):.3f} s"
              f" -> {5.0 / np.median(w):6.1f}x real time; {res.n_rhs} RHS calls "
              f"({np.median(w) / res.n_rhs * 1e6:.2f} us each incl. overhead)")

    print("== energy drift, tau = 0, no friction, falling from qz, 5 s")
    for dt in (1e-3, 5e-4):
        res = simulate_dynamics(robot, robot.named_poses["qz"], np.zeros(6), lambda t, q, v: np.zeros(6),
                                control_period_s=1e-3, duration_s=5.0, dt_s=dt, check_limits=False)
        E = np.array([robot.kinetic_energy(a, b) + robot.potential_energy(a)
                      for a, b in zip(res.q, res.dq, strict=True)])
        scale = max(robot.kinetic_energy(a, b) for a, b in zip(res.q, res.dq, strict=True))
        print(f"  RK4 dt = {dt:g} s: max |E - E0| = {np.abs(E - E[0]).max():.3e} J, "
              f"scale (max kinetic) {scale:.1f} J, relative {np.abs(E - E[0]).max() / scale:.2e}")

    print("== inverse kinematics (Puma560, tool = flange)")
    times = []
    for _ in range(100):
        p, R = robot.tool_pose(robot.random_configuration(rng))
        t0 = time.perf_counter()
        inverse_kinematics(robot, p, R, q0=robot.random_configuration(rng))
        times.append(time.perf_counter() - t0)
    t = np.array(times) * 1e3
    print(f"  100 random reachable poses: median {np.median(t):.2f} ms, p95 {np.percentile(t, 95):.2f} ms, "
          f"max {t.max():.2f} ms")
    for name, pose in PAPER_POSES.items():
        p, R = pose_mm_deg_to_position_rotation(pose)
        t0 = time.perf_counter()
        qs = inverse_kinematics(robot, p, R)
        print(f"  {name:12s} {(time.perf_counter() - t0) * 1e3:6.2f} ms  q = {np.rad2deg(qs).round(2)} deg")
    t0 = time.perf_counter()
    try:
        inverse_kinematics(robot, [3.0, 0.0, 0.0], np.eye(3))
    except IKError as e:
        print(f"  unreachable (3 m): {(time.perf_counter() - t0) * 1e3:.1f} ms -> {e}")

    print("== agreement with the Robotics Toolbox (max abs error over the stored configurations)")
    ref = json.loads(REF.read_text())
    bare, fric = load_robot("puma560", armature=False), load_robot("puma560", friction=True)
    errs = {"M": 0.0, "M_no_armature": 0.0, "g": 0.0, "C dq": 0.0, "rne": 0.0, "rne_friction": 0.0, "fk": 0.0}
    for c in ref["configurations"].values():
        c = {k: np.asarray(v) for k, v in c.items()}
        qq, vv, aa = c["q"], c["dq"], c["ddq"]
        errs["M"] = max(errs["M"], np.abs(robot.mass_matrix(qq) - c["M"]).max())
        errs["M_no_armature"] = max(errs["M_no_armature"], np.abs(bare.mass_matrix(qq) - c["M_no_armature"]).max())
        errs["g"] = max(errs["g"], np.abs(robot.gravity(qq) - c["g"]).max())
        errs["C dq"] = max(errs["C dq"], np.abs(robot.coriolis_matrix(qq, vv) @ vv - c["coriolis_dq"]).max())
        errs["rne"] = max(errs["rne"], np.abs(robot.inverse_dynamics(qq, vv, aa) - c["rne"]).max())
        errs["rne_friction"] = max(errs["rne_friction"],
                                   np.abs(fric.inverse_dynamics(qq, vv, aa) - c["rne_friction"]).max())
        p, _ = robot.tool_pose(qq)
        errs["fk"] = max(errs["fk"], np.abs(p + [0, 0, ref["d1_m"]] - c["fkine"][:3, 3]).max())
    print(f"  toolbox {ref['roboticstoolbox_version']}: " + ", ".join(f"{k} {v:.1e}" for k, v in errs.items()))


if __name__ == "__main__":
    main()
