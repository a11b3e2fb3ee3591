"""The velocity solve A⁻¹ and the Delassus operator W = H A⁻¹ Hᵀ (eq. 36).

W is dense and never assembled: it is a PETSc MatShell whose ``mult`` does
one transposed product, one KSP solve and one product.  The KSP has the
options prefix ``petgran_A_``: a Cholesky factorisation made once by
default (CHOLMOD serial; on two ranks every rank factors the whole A with
CHOLMOD, PCREDUNDANT; MUMPS on more ranks), any KSP/PC from the command line
(``-petgran_A_ksp_type cg -petgran_A_pc_type hypre`` for CG + BoomerAMG).
"""
from petsc4py import PETSc

from . import options
from .errors import ConvergenceError

PREFIX = "petgran_A_"
DEFAULT_RTOL = 1e-10
# CHOLMOD orders A itself (AMD or METIS, whichever fills less), so PETSc's own
# ordering is wasted: 0.35 s on the silo Mesh 4 for the same factor (README)
NATURAL = "natural"


def velocity_solver(A):
    """KSP for A u = f, configured from code defaults then the command line."""
    ksp = PETSc.KSP().create(comm=A.getComm())
    ksp.setOperators(A)
    ksp.setOptionsPrefix(PREFIX)
    # Default: a Cholesky factorisation made once and reused by every
    # Delassus product (CHOLMOD: 1.4-1.6x faster than MUMPS and 7-12x than
    # CG + BoomerAMG on the silo meshes, bench/linear_solvers.md); CG + AMG
    # is -petgran_A_ksp_type cg -petgran_A_pc_type hypre.
    ksp.setType(PETSc.KSP.Type.PREONLY)
    size = A.getComm().getSize()
    # On two ranks, CHOLMOD on every rank (PCREDUNDANT) beats MUMPS's distributed
    # factorisation: silo Meshes 1-4 under mpiexec -n 2, set-up + solve 1.7/1.4/
    # 1.2/1.05x faster (bench/linear_solvers.md); more ranks are not measured: MUMPS.
    if size == 2:
        ksp.getPC().setType(PETSc.PC.Type.REDUNDANT)
        # CHOLMOD only for the default inner Cholesky (it has no LU, as below)
        if PETSc.Options().getString(PREFIX + "redundant_pc_type", "cholesky") == "cholesky":
            options.set_default(PREFIX + "redundant_pc_type", "cholesky")
            options.set_default(PREFIX + "redundant_pc_factor_mat_solver_type", "cholmod")
            options.set_default(PREFIX + "redundant_pc_factor_mat_ordering_type", NATURAL)
    else:
        ksp.getPC().setType(PETSc.PC.Type.CHOLESKY)
    ksp.setTolerances(rtol=DEFAULT_RTOL)
    # BoomerAMG settings measured on vector P2 (DESIGN.md: half the iterations)
    for name, value in (("pc_hypre_boomeramg_strong_threshold", "0.5"),
                        ("pc_hypre_boomeramg_coarsen_type", "HMIS"),
                        ("pc_hypre_boomeramg_interp_type", "ext+i"),
                        ("pc_hypre_boomeramg_nodal_coarsen", "1")):
        options.set_default(PREFIX + name, value)
    ksp.setFromOptions()
    # the factorisation package unless the command line names one: CHOLMOD
    # (sequential, Cholesky only) serial, MUMPS on distributed matrices
    pc = ksp.getPC()
    if not PETSc.Options().hasName(PREFIX + "pc_factor_mat_solver_type"):
        if size > 1 and pc.getType() in (PETSc.PC.Type.CHOLESKY, PETSc.PC.Type.LU):
            pc.setFactorSolverType("mumps")
        elif pc.getType() == PETSc.PC.Type.CHOLESKY:
            pc.setFactorSolverType("cholmod")
            if not PETSc.Options().hasName(PREFIX + "pc_factor_mat_ordering_type"):
                pc.setFactorOrdering(NATURAL)
    ksp.setUp()
    return ksp


def solve(ksp, rhs, sol):
    """ksp.solve with its converged reason checked."""
    ksp.solve(rhs, sol)
    reason = ksp.getConvergedReason()
    if reason < 0:
        name = options.reason_name(PETSc.KSP.ConvergedReason, reason)
        raise ConvergenceError(f"velocity solve (-{PREFIX}) diverged: {name} after "
                               f"{ksp.getIterationNumber()} iterations")
    return ksp.getIterationNumber()


class Delassus:
    """MatShell context: y = H A⁻¹ Hᵀ x, counting products and KSP iterations."""

    def __init__(self, H, ksp):
        # Hᵀ stored explicitly: its product is a plain row-wise one, faster
        # than H's scattered multTranspose
        self.H, self.Ht, self.ksp = H, H.transpose(PETSc.Mat()), ksp
        self.rhs, self.velocity = ksp.getOperators()[0].createVecs()
        self.products = 0
        self.ksp_iterations = 0

    def mult(self, mat, x, y):
        self.Ht.mult(x, self.rhs)
        self.ksp_iterations += solve(self.ksp, self.rhs, self.velocity)
        self.H.mult(self.velocity, y)
        self.products += 1

    def view(self, mat, viewer):
        viewer.printfASCII(f"Delassus operator H A^-1 H^T ({self.products} products so far), velocity KSP:\n")
        self.ksp.view(viewer)


def delassus_operator(H, ksp):
    """W as a PETSc MatShell with a :class:`Delassus` context."""
    context = Delassus(H, ksp)
    rows = H.getSizes()[0]
    W = PETSc.Mat().createPython((rows, rows), context=context, comm=H.getComm())
    W.setUp()
    return W, context
