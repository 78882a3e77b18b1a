"""SymPy proofs of the paper's properties: jupytext percent notebooks, importable as modules.

Each notebook (``p1_u1_vs_x``, ``p2_u2_vs_y``, ``p3_v1_vs_z``, ``p4_line_angle``, ``lyapunov``,
``pairing``) runs as a script (``python proofs/p3_v1_vs_z.py`` prints its report) and exposes
``prove() -> bvs_theory.prove.prover.ProofResult``. :mod:`bvs_theory.proofs.run_all` runs them all and
renders tables, JSON and Markdown reports; :mod:`bvs_theory.proofs.common` holds shared helpers.
"""
