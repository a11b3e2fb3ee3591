"""The linear system of one interior-point step (:mod:`.primal_dual`), in two forms.

A step solves A δu − Hᵀδλ = r with δλ = c − D δγ, δγ = H δu (D: one s × s
block per point, from the point law's linearisation).

- **reduced**: K δu = r + Hᵀc, K = A + HᵀDH on the velocity alone.  Where
  a point's stress touches one cell (P2-P1d) HᵀDH has A's sparsity; K is
  nonsingular even where W = HA⁻¹Hᵀ is rank deficient (λ not unique).
- **augmented**: [[A, −Hᵀ], [H, D⁻¹]] (δu, δλ) = (r, D⁻¹c), the D rows
  multiplied by D⁻¹.  It keeps H's sparsity, where continuous stress (P2-P1:
  a vertex's stress couples its patch) makes HᵀDH far denser than A (silo
  Mesh 2, μ 0.5: 11 s against 511 s, notes §25); it is singular in the limit
  where W is rank deficient at rigid points: P2-P1d, whose stress has more
  components than the velocity dofs, hence not the default there (P2-P1's W
  has rank 1928 of 1974 on the silo's Mesh 1, and its path converges, notes
  §25, §28).

Both factor by MUMPS's LU (prefix ``petgran_pd_``) but the reduced Cholesky
of the Cadoux form (K SPD: CHOLMOD serial, MUMPS distributed), unless the
command line names a package.
"""
import numpy as np
import scipy.sparse as sp
from petsc4py import PETSc

from .. import options
from ..errors import ConvergenceError, petsc_message

MUMPS_REGROWTHS = 6          # ICNTL(14) doubled up to 6 times (20 % to 1280 %) on a short workspace
BLOCK_SHIFT = 1e-14          # relative, on a block of D singular in floating point (AugmentedSystem.factor)


class NotPositiveDefinite(ConvergenceError):
    """K's Cholesky factorisation met a non-positive pivot: K = A + HᵀDH is
    SPD in exact arithmetic (the Cadoux form), not in floating point once D
    spans more than the working precision (τ near 1e-12, notes §26)."""


def nonzeros(M):
    """M's stored entries, over every rank."""
    return M.getInfo(PETSc.Mat.InfoType.GLOBAL_SUM)["nz_used"]


def _ksp(comm, prefix, cholesky):
    """A direct solve: LU by MUMPS, serial too (UMFPACK's 32-bit workspace
    runs out on the silo's Mesh 4 and it is 1.3-2.5x slower on Meshes 2-3,
    notes §20), or Cholesky (CHOLMOD serial, MUMPS distributed); the
    command line may name another package."""
    ksp = PETSc.KSP().create(comm=comm)
    ksp.setOptionsPrefix(prefix)
    ksp.setType(PETSc.KSP.Type.PREONLY)
    pc = ksp.getPC()
    if cholesky:
        pc.setType(PETSc.PC.Type.CHOLESKY)
        pc.setFactorSolverType("cholmod" if comm.getSize() == 1 else "mumps")
    else:
        pc.setType(PETSc.PC.Type.LU)
        pc.setFactorSolverType("mumps")
    ksp.setFromOptions()
    return ksp


def _set_up(ksp, M):
    """Factor M; MUMPS's INFOG(1) = -8 or -9 (its workspace estimate too
    small: the delayed pivots of a nearly singular matrix late in a run,
    notes §20): again, analysis included (PETSc's MUMPS skips a numerical
    factorisation after a failed one), with ICNTL(14), the workspace's
    relaxation in percent, doubled, as MUMPS's guide advises."""
    ksp.setOperators(M)
    ksp.setUp()
    pc = ksp.getPC()
    if pc.getFactorSolverType() != "mumps":
        return
    for _ in range(MUMPS_REGROWTHS):
        factor = pc.getFactorMatrix()
        if factor.getMumpsInfog(1) not in (-8, -9):
            return
        relaxation = 2 * max(factor.getMumpsIcntl(14), 1)
        ksp.reset()
        ksp.setOperators(M)
        pc.setFactorSetUpSolverType()
        pc.getFactorMatrix().setMumpsIcntl(14, relaxation)
        ksp.setUp()


def _solve(ksp, rhs, x, prefix):
    ksp.solve(rhs, x)
    reason = ksp.getConvergedReason()
    if reason < 0:
        pc = ksp.getPC()
        package = (f" (MUMPS INFOG(1) = {pc.getFactorMatrix().getMumpsInfog(1)})"
                   if pc.getFactorSolverType() == "mumps" else "")
        raise ConvergenceError(f"primal-dual linear solve (-{prefix}) failed: "
                               f"{options.reason_name(PETSc.KSP.ConvergedReason, reason)}{package}")


class ReducedSystem:
    """K = A + HᵀDH, factored once per step."""
    name = "reduced"

    def __init__(self, A, H, Ht, n, s, prefix, cholesky):
        self.A, self.H, self.Ht, self.n, self.s, self.prefix = A, H, Ht, n, s, prefix
        self.K = self.DH = self.HtDH = self.A_K = None
        self.ksp = _ksp(A.getComm(), prefix, cholesky)
        self.factorisations = 0
        self._padded()
        self.rhs, self.q = A.createVecs()[0], H.createVecs()[1]

    def _padded(self):
        """H̃ = [H; I] and the CSR pattern of D̃ = diag(D, 0): H̃ᵀD̃H̃ = HᵀDH
        with a structural diagonal, so that its pattern holds A's (whose
        Dirichlet rows are identity rows, where H's columns are empty) and
        K = A + HᵀDH is a copy and an axpy of value arrays (PETSc adds a
        subset pattern row by row: 7 % of the silo's Mesh 4 solve)."""
        n, s = self.n, self.s
        rows, cols, values = self.H.getValuesCSR()
        first, last = self.A.getOwnershipRange()
        own = last - first
        (stress_local, stress), velocity = self.H.getSizes()
        self.Hx = PETSc.Mat().createAIJWithArrays(
            size=((stress_local + own, stress + self.A.getSize()[0]), velocity),
            csr=(np.concatenate([rows, rows[-1] + np.arange(1, own + 1)]).astype(PETSc.IntType),
                 np.concatenate([cols, np.arange(first, last)]).astype(PETSc.IntType),
                 np.concatenate([values, np.ones(own)])), comm=self.A.getComm())
        self.Hxt = self.Hx.transpose(PETSc.Mat())
        start = self.Hx.getOwnershipRange()[0]
        self.indptr = np.concatenate([np.arange(0, n * s * s + 1, s), n * s * s + np.arange(1, own + 1)]
                                     ).astype(PETSc.IntType)
        self.indices = np.concatenate([(start + (np.arange(n * s) // s * s)[:, None] + np.arange(s)).ravel(),
                                       start + n * s + np.arange(own)]).astype(PETSc.IntType)
        self.padding = np.zeros(own)

    def factor(self, D):
        """K = A + Hᵀ D H and its factorisation; after the first call the
        products and K keep their patterns."""
        structure = PETSc.Mat.Structure
        size = self.Hx.getSizes()[0]
        Dm = PETSc.Mat().createAIJWithArrays(size=(size, size), comm=self.A.getComm(),
                                             csr=(self.indptr, self.indices, np.concatenate([D.ravel(),
                                                                                             self.padding])))
        if self.K is None:
            self.DH = Dm.matMult(self.Hx)
            self.HtDH = self.Hxt.matMult(self.DH)
            self.K = self.HtDH.copy()
            self.K.axpy(1.0, self.A, structure=structure.DIFFERENT_NONZERO_PATTERN)
            self.A_K = self.K.duplicate()                  # A in K's pattern
            self.A_K.axpy(1.0, self.A, structure=structure.SUBSET_NONZERO_PATTERN)
            self.product_structure = (structure.SAME_NONZERO_PATTERN if nonzeros(self.K) == nonzeros(self.HtDH)
                                      else structure.SUBSET_NONZERO_PATTERN)
        else:
            Dm.matMult(self.Hx, result=self.DH)
            self.Hxt.matMult(self.DH, result=self.HtDH)
            self.A_K.copy(self.K, structure=structure.SAME_NONZERO_PATTERN)
            self.K.axpy(1.0, self.HtDH, structure=self.product_structure)
        Dm.destroy()
        self.factorisations += 1
        cholmod = self.ksp.getPC().getFactorSolverType() == "cholmod"
        try:
            # CHOLMOD prints a warning of its own on a non-positive pivot: the error below says it once
            with options.inserted({f"{self.prefix}mat_cholmod_print": "0"} if cholmod else {}):
                _set_up(self.ksp, self.K)
        except PETSc.Error as err:
            if not cholmod:
                raise
            raise NotPositiveDefinite(f"primal-dual Cholesky factorisation (-{self.prefix}) failed: "
                                      f"{petsc_message(err)}") from None

    def solve(self, r, c, du):
        """du ← δu of the step for the right-hand side r (a velocity Vec) and
        c ((n, s) array, or None for 0)."""
        r.copy(self.rhs)
        if c is not None:
            self.q.array[:] = c.ravel()
            self.Ht.multAdd(self.q, self.rhs, self.rhs)
        _solve(self.ksp, self.rhs, du, self.prefix)

    def free_velocity(self, l, u):
        """u ← A⁻¹l (K at D = 0)."""
        self.factor(np.zeros((self.n, self.s, self.s)))
        _solve(self.ksp, l, u, self.prefix)

    def destroy(self):
        for obj in (self.ksp, self.K, self.DH, self.HtDH, self.A_K, self.Hx, self.Hxt, self.rhs, self.q):
            if obj is not None:
                obj.destroy()


class AugmentedSystem:
    """[[A, −Hᵀ], [H, D⁻¹]] in one AIJ matrix whose D⁻¹ blocks are
    overwritten each step; the start u = A⁻¹l by A's Cholesky (CHOLMOD
    serial, MUMPS distributed; prefix ``petgran_pd_start_``), factored once."""
    name = "augmented"

    def __init__(self, A, H, Ht, n, s, prefix):
        self.A, self.H, self.n, self.s, self.prefix = A, H, n, s, prefix
        self._assemble(Ht)
        self.ksp = _ksp(A.getComm(), prefix, cholesky=False)
        self.start_ksp = None
        self.factorisations = 0
        self.rhs, self.x = self.M.createVecs()

    def _assemble(self, Ht):
        """M with its rows numbered rank by rank, a rank's velocity rows then
        its stress rows; the CSR of its D blocks for the overwrites."""
        n, s = self.n, self.s
        velocity = np.asarray(self.A.getOwnershipRanges())
        stress = np.asarray(self.H.getOwnershipRanges())
        offsets = velocity[:-1] + stress[:-1]

        def renumbered(index, ranges, after):
            rank = np.searchsorted(ranges, index, side="right") - 1
            return offsets[rank] + after[rank] + index - ranges[rank]

        no_shift, velocity_sizes = np.zeros(len(offsets), dtype=int), np.diff(velocity)
        v0, v1 = self.A.getOwnershipRange()
        own_v, own_s = v1 - v0, n * s
        blocks = []                                     # (local rows, columns, values)
        for matrix, row_shift, columns, sign in ((self.A, 0, (velocity, no_shift), 1.0),
                                                 (Ht, 0, (stress, velocity_sizes), -1.0),
                                                 (self.H, own_v, (velocity, no_shift), 1.0)):
            indptr, indices, values = matrix.getValuesCSR()
            rows = np.repeat(np.arange(len(indptr) - 1), np.diff(indptr)) + row_shift
            blocks.append((rows, renumbered(indices, *columns), sign * values))
        first_stress = offsets[self.A.getComm().getRank()] + own_v
        d_rows = own_v + np.repeat(np.arange(own_s), s)
        self.d_columns = (first_stress + (np.arange(own_s) // s * s)[:, None] + np.arange(s)).ravel()
        blocks.append((d_rows, self.d_columns, np.ones(own_s * s)))
        rows, columns, values = (np.concatenate(part) for part in zip(*blocks))
        size = velocity[-1] + stress[-1]
        merged = sp.csr_matrix((values, (rows, columns)), shape=(own_v + own_s, size))
        merged.sort_indices()
        self.M = PETSc.Mat().createAIJWithArrays(
            size=((own_v + own_s, size), (own_v + own_s, size)), comm=self.A.getComm(),
            csr=(merged.indptr.astype(PETSc.IntType), merged.indices.astype(PETSc.IntType), merged.data))
        self.d_indptr = np.concatenate([np.zeros(own_v, dtype=int), np.arange(0, own_s * s + 1, s)]
                                       ).astype(PETSc.IntType)
        self.d_columns = self.d_columns.astype(PETSc.IntType)
        self.own_v = own_v

    def factor(self, D):
        """The D⁻¹ blocks into M and its factorisation."""
        try:
            self.D_inv = np.linalg.inv(D)
        except np.linalg.LinAlgError:
            # a block singular in floating point (a cone pair at its boundary: W² of rank one): that block
            # shifted by 1e-14 of its size, known to its rounding only; the refinement on (35a) corrects it
            singular = np.linalg.det(D) == 0.0
            shifted = D.copy()
            shifted[singular] += BLOCK_SHIFT * np.abs(D[singular]).max(axis=(1, 2))[:, None, None] * np.eye(self.s)
            try:
                self.D_inv = np.linalg.inv(shifted)
            except np.linalg.LinAlgError:
                raise ConvergenceError("primal-dual augmented system: a point's block D is zero; "
                                       "-petgran_pd_system reduced solves without it") from None
        self.M.setValuesCSR(self.d_indptr, self.d_columns, self.D_inv.ravel())
        self.M.assemble()
        _set_up(self.ksp, self.M)
        self.factorisations += 1

    def solve(self, r, c, du):
        """du ← δu of the step for r and c (None for 0): the velocity part of
        M⁻¹(r, D⁻¹c)."""
        self.rhs.array[:self.own_v] = r.array
        self.rhs.array[self.own_v:] = 0.0 if c is None else np.einsum("nij,nj->ni", self.D_inv, c).ravel()
        _solve(self.ksp, self.rhs, self.x, self.prefix)
        du.array[:] = self.x.array[:self.own_v]

    def free_velocity(self, l, u):
        """u ← A⁻¹l by A's Cholesky, factored at the first call."""
        if self.start_ksp is None:
            self.start_ksp = _ksp(self.A.getComm(), self.prefix + "start_", cholesky=True)
            _set_up(self.start_ksp, self.A)
            self.factorisations += 1
        _solve(self.start_ksp, l, u, self.prefix + "start_")

    def destroy(self):
        for obj in (self.ksp, self.start_ksp, self.M, self.rhs, self.x):
            if obj is not None:
                obj.destroy()
