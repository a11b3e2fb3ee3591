"""The PETSc copies of the scipy matrices and arrays (algebra.py): the
renumbered matrix is the scipy one, entry for entry, the velocity matrix
keeps the node blocks (BoomerAMG's nodal coarsening needs them), and a
vector comes back in scikit-fem's numbering."""
import numpy as np
import scipy.sparse as sp
from petsc4py import PETSc

from petgran.linalg.layout import Layout

RNG = np.random.default_rng(5)
NODES, POINTS, DIM, STRESS = 40, 30, 2, 3


def layout():
    return Layout.build(RNG.random((NODES, DIM)), RNG.random((POINTS, DIM)), STRESS, PETSc.COMM_SELF)


def dense(mat):
    return mat.convert("dense", PETSc.Mat()).getDenseArray()     # a copy: convert(type) is in place


def test_matrices_are_the_scipy_ones_renumbered_with_node_blocks():
    lay = layout()
    n_u, n_s = NODES * DIM, POINTS * STRESS
    A = (sp.random(n_u, n_u, density=0.2, random_state=1) + sp.eye(n_u)).tocsr()
    H = sp.random(n_s, n_u, density=0.2, random_state=2, format="coo")     # not CSR: converted
    A_p, H_p = lay.matrix(A, "velocity", "velocity"), lay.matrix(H, "stress", "velocity")
    dofs, stress = lay.dof_order, lay.stress_order()
    assert np.array_equal(dense(A_p), A.toarray()[np.ix_(dofs, dofs)])
    assert np.array_equal(dense(H_p), H.toarray()[np.ix_(stress, dofs)])
    assert A_p.getBlockSize() == DIM and H_p.getBlockSize() == 1


def test_a_vector_comes_back_in_the_original_numbering():
    lay = layout()
    values = RNG.random(NODES * DIM)
    vec = lay.vector(values, "velocity")
    assert vec.getBlockSize() == DIM
    assert np.array_equal(lay.gather(vec, "velocity"), values)
