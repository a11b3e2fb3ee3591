"""CHOLMOD's factor through ctypes (petgran/linalg/cholmod.py): its halves,
the unknowns kept last and its trailing block, the subdomain solver on one rank."""
import numpy as np
import pytest
import scipy.sparse as sp
from petsc4py import PETSc

import petgran  # noqa: F401
from petgran.errors import ConvergenceError
from petgran.linalg.cholmod import Factor
from petgran.linalg.subdomains import subdomain_inverse


def laplacian(n, shift=0.1):
    """The 5-point Laplacian of an n × n grid plus ``shift`` I: SPD, with fill."""
    one = sp.diags([-np.ones(n - 1), 2 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1])
    return (sp.kron(one, sp.eye(n)) + sp.kron(sp.eye(n), one) + shift * sp.eye(n * n)).tocsr()


def test_the_two_halves_solve_the_system():
    A = laplacian(30)
    x = np.random.default_rng(0).random(A.shape[0])
    factor = Factor(A)
    assert np.abs(factor.backward(factor.forward(A @ x)) - x).max() < 1e-12
    block = np.random.default_rng(1).random((A.shape[0], 3))
    assert np.abs(factor.backward(factor.forward(A @ block)) - block).max() < 1e-12
    factor.free()


def test_the_trailing_block_is_the_schur_complement_of_the_unknowns_kept_last():
    """P = [CHOLMOD's order of the others, the last ones in their order]: L's
    trailing block L_K satisfies L_K L_Kᵀ = A_KK − A_KI A_II⁻¹ A_IK."""
    A = laplacian(20)
    n, last = A.shape[0], 37
    factor = Factor(A, last=last)
    assert np.array_equal(factor.perm[n - last:], np.arange(n - last, n))
    assert not np.array_equal(factor.perm[:n - last], np.arange(n - last))     # (a fill-reducing order)
    dense = A.toarray()
    lead = n - last
    schur = dense[lead:, lead:] - dense[lead:, :lead] @ np.linalg.solve(dense[:lead, :lead], dense[:lead, lead:])
    trailing = factor.trailing()
    assert np.allclose(np.triu(trailing, 1), 0.0)
    assert np.abs(trailing @ trailing.T - schur).max() < 1e-12 * np.abs(schur).max()
    x = np.random.default_rng(2).random(n)
    assert np.abs(factor.backward(factor.forward(A @ x)) - x).max() < 1e-12


def test_an_indefinite_matrix_is_refused_with_its_column():
    A = laplacian(10, shift=-1.0)          # eigenvalues from -1 + O(h²): indefinite
    with pytest.raises(ConvergenceError, match="not positive definite"):
        Factor(A, what="test matrix")


def test_the_subdomain_solver_on_one_rank_is_a_whole_factor():
    """No ghosts: no interface, one factor; A⁻¹ through PCMAT as on more ranks."""
    A0 = laplacian(25)
    A = PETSc.Mat().createAIJWithArrays(A0.shape, (A0.indptr.astype(PETSc.IntType), A0.indices.astype(
        PETSc.IntType), A0.data), comm=PETSc.COMM_SELF)
    inverse = subdomain_inverse(A, np.array([], dtype=np.int64))
    x, b = A.createVecs()
    x.setArray(np.random.default_rng(3).random(A0.shape[0]))
    y = x.duplicate()
    A.mult(x, b)
    inverse.mult(b, y)
    assert inverse.getPythonContext().interface_size == 0
    assert np.abs(y.array - x.array).max() < 1e-12
    for obj in (inverse, A, x, b, y):
        obj.destroy()
