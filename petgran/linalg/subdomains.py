"""The velocity solve on several ranks: each rank's Cholesky factor of its subdomain, a dense interface.

A direct non-overlapping domain decomposition of the SPD velocity matrix A
(a PETSc MatPython of A⁻¹, applied by PCMAT).  The interface Γ: the dofs the cells of two
ranks share; the interior I_r of rank r: the other rows it owns, in its
cells alone, which couple to its own rows and to Γ only, so with the
interior first

    A = [A_II  A_IΓ]     A_II block diagonal over the ranks.
        [A_ΓI  A_ΓΓ]

Rank r factors, with CHOLMOD, M_r = A[I_r ∪ K_r] (K_r: the interface rows
its interior touches, ordered last): P M_r Pᵀ = L Lᵀ, L = [L_I 0; Cᵀ L_K],
Cᵀ = A_KI Pᵀ L_I⁻ᵀ.  The interface's Schur complement

    S = A_ΓΓ − Σ_r C_rᵀ C_r = A_ΓΓ + Σ_r (L_K L_Kᵀ − A_KK)

is dense, summed once over the ranks and factored on each.  A solve x = A⁻¹b
is one forward half on every rank ([b_I; 0] → [t; z]: C_rᵀ t = −L_K z), the
interface's right-hand side g = b_Γ + Σ_r L_K z (one allreduce of |Γ|
numbers), x_Γ = S⁻¹ g, and one backward half on every rank ([t; L_Kᵀ x_K] →
x_I): a triangular pair on each rank's part instead of the distributed
pair of the whole factor (bench/parallel/notes.md).  S is |Γ|² on every
rank: the interface of a few ranks, not of hundreds.
"""
import numpy as np
import scipy.linalg
import scipy.sparse as sp
from mpi4py import MPI
from petsc4py import PETSc

from ..errors import ConvergenceError
from .cholmod import Factor

# The largest interface made dense on every rank (|Γ|² doubles: 0.8 GB at
# 10 000, and as many per product read): past it the velocity solver is
# MUMPS's (bench/parallel/notes.md, the projection; Mesh 4 on two ranks: 810,
# the 3D silo of 804 k dofs: 6387)
MAX_INTERFACE = 10000


class InterfaceTooLarge(Exception):
    """The ranks' interface is past MAX_INTERFACE (raised on every rank)."""


def subdomain_inverse(A, ghosts):
    """A⁻¹ as a MatPython (its factors made here): ``ghosts``, the global
    indices of the dofs of this rank's cells that another rank owns (each
    is in the cells of both: the ghosts of all ranks are the interface)."""
    inverse = PETSc.Mat().createPython(A.getSizes(), context=SubdomainCholesky(A, ghosts), comm=A.getComm())
    inverse.setUp()
    return inverse


class SubdomainCholesky:
    """MatPython context: A⁻¹ by subdomain factors and a dense interface
    (above).  (A MatPython, not a PCPYTHON: PETSc may destroy a PC in
    PetscFinalize, and a Python PC's reset can no longer be called then.)"""

    def __init__(self, A, ghosts):
        self.factor = None
        comm = A.getComm().tompi4py()
        shared = np.concatenate(comm.allgather(np.asarray(ghosts, dtype=np.int64)))
        start, end = A.getOwnershipRange()
        mine = np.zeros(end - start, dtype=bool)              # the interface rows this rank owns
        mine[shared[(shared >= start) & (shared < end)] - start] = True
        gamma = np.concatenate(comm.allgather(start + np.flatnonzero(mine)))    # (ascending: rank by rank)
        self.interface_size = n_gamma = len(gamma)
        if n_gamma > MAX_INTERFACE:
            raise InterfaceTooLarge(n_gamma)
        self.interior, self.own_gamma = np.flatnonzero(~mine), np.flatnonzero(mine)     # local rows
        self.own_slots = np.searchsorted(gamma, start + self.own_gamma)
        indptr, columns, values = A.getValuesCSR()
        rows = np.repeat(np.arange(end - start), np.diff(indptr))
        slot = np.minimum(np.searchsorted(gamma, columns), max(n_gamma - 1, 0))
        on_gamma = gamma[slot] == columns if n_gamma else np.zeros(len(columns), dtype=bool)
        interior_rows = ~mine[rows]
        apart = not np.any(interior_rows & ~on_gamma & ((columns < start) | (columns >= end)))
        if not comm.allreduce(apart, op=MPI.LAND):
            raise ValueError("the shared dofs given do not separate the ranks' rows")
        touched = np.unique(columns[interior_rows & on_gamma])            # K_r, global
        self.k_slots = np.searchsorted(gamma, touched)
        schur = np.zeros((n_gamma, n_gamma))
        keep = mine[rows] & on_gamma                     # A_ΓΓ: from the interface rows each rank owns
        np.add.at(schur, (self.own_slots[np.searchsorted(self.own_gamma, rows[keep])], slot[keep]), values[keep])
        del indptr, columns, values, rows, slot, on_gamma, interior_rows, keep
        local = self._local_matrix(A, start + self.interior, touched)      # (collective)
        failure = None
        if len(self.interior):
            n_i = len(self.interior)
            schur[np.ix_(self.k_slots, self.k_slots)] -= local[n_i:, n_i:].toarray()
            try:
                self.factor = Factor(local, last=len(touched), what="velocity matrix of this rank's subdomain")
                self.trailing = self.factor.trailing()
                schur[np.ix_(self.k_slots, self.k_slots)] += self.trailing @ self.trailing.T
            except (ConvergenceError, MemoryError) as err:
                failure = f"rank {comm.rank}: {err}"
            del local
        failures = [f for f in comm.allgather(failure) if f]       # (every rank raises, none waits)
        if failures:
            raise ConvergenceError(failures[0])
        comm.Allreduce(MPI.IN_PLACE, schur)
        self.schur = scipy.linalg.cho_factor(schur, lower=True, check_finite=False) if n_gamma else None
        self.comm = comm

    @staticmethod
    def _local_matrix(A, interior, touched):
        """A[I_r ∪ K_r] (scipy CSR, the interior first), the interface rows
        fetched from their owners."""
        wanted = np.concatenate([interior, touched]).astype(PETSc.IntType)
        order = np.argsort(wanted, kind="stable")
        index = PETSc.IS().createGeneral(wanted[order], comm=PETSc.COMM_SELF)
        sub, = A.createSubMatrices(index, index)
        indptr, indices, data = sub.getValuesCSR()
        for obj in (sub, index):
            obj.destroy()
        place = np.empty_like(order)
        place[order] = np.arange(len(order))          # sorted position → [I, K] position
        sorted_local = sp.csr_matrix((data, indices, indptr), shape=(len(wanted), len(wanted)))
        return sorted_local[place][:, place].tocsr()

    def mult(self, mat, x, y):
        b = x.getArray(readonly=True)
        g = np.zeros(self.interface_size)
        g[self.own_slots] = b[self.own_gamma]
        n_i = len(self.interior)
        if n_i:
            z = self.factor.forward(np.concatenate([b[self.interior], np.zeros(len(self.k_slots))]))
            g[self.k_slots] += self.trailing @ z[n_i:]
        self.comm.Allreduce(MPI.IN_PLACE, g)
        x_gamma = scipy.linalg.cho_solve(self.schur, g, check_finite=False) if self.interface_size else g
        out = y.getArray()
        out[self.own_gamma] = x_gamma[self.own_slots]
        if n_i:
            z[n_i:] = self.trailing.T @ x_gamma[self.k_slots]
            out[self.interior] = self.factor.backward(z)[:n_i]

    def view(self, mat, viewer):
        viewer.printfASCII(f"  subdomain Cholesky (CHOLMOD on each rank), dense interface of "
                           f"{self.interface_size} unknowns\n")

