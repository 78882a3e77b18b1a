"""bvs_theory: uncalibrated visual servoing with a two-camera bi-axial parallel configuration.

The numerical core (geometry, camera, features, robot, controllers, closed loop,
analysis) is pure NumPy/SciPy/Pinocchio; plotting lives only in
:mod:`bvs_theory.plots`, input/output at the edges (:mod:`bvs_theory.config`,
:mod:`bvs_theory.cli`). Conventions are those of ``THEORY.md``.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
