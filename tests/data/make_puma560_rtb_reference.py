"""Produce ``puma560_rtb_reference.json``: Puma560 dynamics from the Robotics Toolbox.

The Robotics Toolbox for Python (Corke) is *not* a dependency of bvs_theory. This script
documents how the reference values used by ``tests/test_robot.py`` were produced, in a
throwaway virtual environment::

    python3 -m venv /tmp/rtbvenv
    /tmp/rtbvenv/bin/pip install roboticstoolbox-python
    /tmp/rtbvenv/bin/python tests/data/make_puma560_rtb_reference.py

Model: ``rtb.models.DH.Puma560().nofriction(coulomb=True, viscous=True)`` (classical parameters of Corke &
Armstrong-Helouvry 1994, standard DH). Its ``d1 = 0.67183`` m pedestal only shifts the
tool height (M, C, g do not depend on it); the stored ``fkine`` is the toolbox's own,
pedestal included. ``inertia()`` and ``rne()`` include the rotor inertia G^2 Jm;
``M_no_armature`` is ``inertia()`` of a copy with every ``Jm = 0``. ``rne_friction`` is
``rne()`` of the full model (viscous ``G^2 B`` and Coulomb ``|G| Tc`` joint friction).
Note: plain ``nofriction()`` removes only the Coulomb part.
"""

from __future__ import annotations

import importlib.metadata as md
import json
from pathlib import Path

import numpy as np
import roboticstoolbox as rtb


def main() -> None:
    full = rtb.models.DH.Puma560()
    robot = rtb.models.DH.Puma560().nofriction(coulomb=True, viscous=True)
    bare = rtb.models.DH.Puma560().nofriction(coulomb=True, viscous=True)
    for link in bare.links:
        link.Jm = 0.0
    rng = np.random.default_rng(20240604)
    qlim = np.asarray(robot.qlim)
    configs = {
        "qz": robot.qz,
        "qr": robot.qr,
        "qn": robot.qn,
        "qs": robot.qs,
        "random": rng.uniform(qlim[0], qlim[1]),
    }
    out: dict = {
        "source": "Robotics Toolbox for Python, rtb.models.DH.Puma560().nofriction(coulomb=True, "
                  "viscous=True); rne_friction from rtb.models.DH.Puma560()",
        "roboticstoolbox_version": md.version("roboticstoolbox-python"),
        "spatialmath_version": md.version("spatialmath-python"),
        "script": "tests/data/make_puma560_rtb_reference.py",
        "d1_m": float(robot.links[0].d),
        "gravity": [float(x) for x in robot.gravity],
        "units": "SI: rad, rad/s, rad/s^2, kg m^2, N m, m",
        "configurations": {},
    }
    for name, q in configs.items():
        q = np.asarray(q, dtype=float)
        dq = rng.uniform(-1.5, 1.5, 6)
        ddq = rng.uniform(-3.0, 3.0, 6)
        out["configurations"][name] = {
            "q": q.tolist(),
            "dq": dq.tolist(),
            "ddq": ddq.tolist(),
            "M": np.asarray(robot.inertia(q)).tolist(),
            "M_no_armature": np.asarray(bare.inertia(q)).tolist(),
            "g": np.asarray(robot.gravload(q)).tolist(),
            "coriolis_dq": (np.asarray(robot.coriolis(q, dq)) @ dq).tolist(),
            "rne": np.asarray(robot.rne(q, dq, ddq)).tolist(),
            "rne_friction": np.asarray(full.rne(q, dq, ddq)).tolist(),
            "fkine": np.asarray(robot.fkine(q).A).tolist(),
        }
    path = Path(__file__).with_name("puma560_rtb_reference.json")
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
