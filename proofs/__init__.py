"""SymPy proofs of the paper's properties, as jupytext percent notebooks (see proofs/README)."""
