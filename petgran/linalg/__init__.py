"""Algebra layer: the PETSc layout of the unknowns, the velocity solve and the Delassus operator."""
