"""The velocity solve A⁻¹ and the Delassus operator W = H A⁻¹ Hᵀ (eq. 36).

W is dense and never assembled: it is a PETSc MatShell whose ``mult`` does
one transposed product, one KSP solve and one product.  The KSP has the
options prefix ``petgran_A_``: a Cholesky factorisation made once by
default (CHOLMOD serial; on more ranks CHOLMOD on each rank's subdomain with
a dense interface, :mod:`.subdomains`: no rank holds the whole factor), any
KSP/PC from the command line (``-petgran_A_pc_type cholesky`` for MUMPS's
distributed Cholesky, ``-petgran_A_pc_type redundant`` for CHOLMOD of the
whole A on every rank, ``-petgran_A_ksp_type cg -petgran_A_pc_type hypre``
for CG + BoomerAMG, ``-petgran_A_pc_type gamg`` for CG + GAMG; both AMGs get
the rigid-body modes as A's near-null space).
"""
from petsc4py import PETSc

from .. import options
from ..errors import ConvergenceError
from .subdomains import InterfaceTooLarge, subdomain_inverse

PREFIX = "petgran_A_"
DEFAULT_RTOL = 1e-10
# CHOLMOD orders A itself (AMD or METIS, whichever fills less): PETSc's own
# ordering would be wasted work (bench/README.md)
NATURAL = "natural"


# BoomerAMG for vector P2 (strong threshold, HMIS, ext+i, nodal): half the CG
# iterations of hypre's defaults (bench/README.md)
BOOMERAMG = {"pc_hypre_boomeramg_strong_threshold": "0.5", "pc_hypre_boomeramg_coarsen_type": "HMIS",
             "pc_hypre_boomeramg_interp_type": "ext+i", "pc_hypre_boomeramg_nodal_coarsen": "1"}
# -petgran_A_pc_type redundant: CHOLMOD of the whole A on every rank (a little
# faster than MUMPS on two ranks, bench/parallel/notes.md, but each rank holds
# the whole factor)
REDUNDANT_CHOLMOD = {"redundant_pc_type": "cholesky", "redundant_pc_factor_mat_solver_type": "cholmod",
                     "redundant_pc_factor_mat_ordering_type": NATURAL}


# The algebraic multigrids that read A's near-null space (PCHYPRE: with
# -pc_hypre_boomeramg_vec_interp_variant, its interpolation vectors)
NEAR_NULL_SPACE_PCS = (PETSc.PC.Type.GAMG, PETSc.PC.Type.HYPRE)


def velocity_solver(A, coordinates=None, ghosts=None):
    """KSP for A u = f: a Cholesky factorisation made once and reused by every
    Delassus product (CHOLMOD serial, CHOLMOD on each rank's subdomain on
    more: bench/linear_solvers.md, bench/parallel/notes.md), any KSP/PC from
    the command line; the code defaults are merged under the prefix only
    while the KSP reads its options.  ``ghosts``: the global indices of this
    rank's velocity dofs that another rank owns (the subdomains' interface;
    without them, or past an interface of ``subdomains.MAX_INTERFACE``
    dofs, MUMPS is the default on more than one rank).
    ``coordinates``: a callable returning a velocity Vec (block size d) of
    each dof's node coordinate along the dof's component, called only for
    an algebraic multigrid: the rigid-body modes made from it are A's
    near-null space (the translations and rotations: zero strain rate)."""
    ksp = PETSc.KSP().create(comm=A.getComm())
    ksp.setOptionsPrefix(PREFIX)
    ksp.setType(PETSc.KSP.Type.PREONLY)
    size = A.getComm().getSize()
    defaults = {PREFIX + name: value for name, value in BOOMERAMG.items()}
    given = PETSc.Options()
    inverse = None
    if size > 1 and ghosts is not None and not any(
            given.hasName(PREFIX + name) for name in ("pc_type", "pc_factor_mat_solver_type")):
        try:
            inverse = subdomain_inverse(A, ghosts)       # PCMAT applies it: A⁻¹ x
        except InterfaceTooLarge:                        # (on every rank): MUMPS's distributed factor
            pass
    if inverse is not None:
        ksp.setOperators(A, inverse)
        inverse.destroy()
        ksp.getPC().setType(PETSc.PC.Type.MAT)
    else:
        ksp.setOperators(A)
        ksp.getPC().setType(PETSc.PC.Type.CHOLESKY)
    # CHOLMOD for a redundant inner Cholesky unless named otherwise (it has no LU)
    if given.getString(PREFIX + "pc_type", "") == "redundant" and \
            given.getString(PREFIX + "redundant_pc_type", "cholesky") == "cholesky":
        defaults.update({PREFIX + name: value for name, value in REDUNDANT_CHOLMOD.items()})
    ksp.setTolerances(rtol=DEFAULT_RTOL)
    with options.inserted(defaults):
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
        if coordinates is not None and pc.getType() in NEAR_NULL_SPACE_PCS:
            vec = coordinates()
            modes = PETSc.NullSpace().createRigidBody(vec)
            A.setNearNullSpace(modes)
            modes.destroy(), vec.destroy()
        ksp.setUp()                  # the factorisation (PCREDUNDANT reads its inner options here)
    return ksp


def pc_name(ksp):
    """The velocity KSP's preconditioner for the statistics: PETSc's name,
    "subdomain_cholesky" for the multi-rank default (a PCMAT of it)."""
    kind = ksp.getPC().getType()
    return "subdomain_cholesky" if kind == PETSc.PC.Type.MAT else kind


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
    """W as a PETSc MatShell with a :class:`Delassus` context (any SPD
    operator in place of A: the KSP's)."""
    context = Delassus(H, ksp)
    rows = H.getSizes()[0]
    W = PETSc.Mat().createPython((rows, rows), context=context, comm=H.getComm())
    W.setUp()
    return W, context


def stiffened_delassus(A, H, coordinates, ghosts, xi, sigma):
    """V = H B⁻¹ Hᵀ with B = A + Hᵀ(Ξ/σ)H (ξ: a stress Vec of the ξ_q per
    component), a MatShell over a second factorisation made once: by
    Woodbury, (W + σΞ⁻¹)⁻¹ = (Ξ − ΞVΞ/σ)/σ, ADMM's λ-step for any A
    (:mod:`..solvers.inner.admm`).  B has A's sparsity (H couples the dofs
    of one cell) and is factorised like A (rigid motions have no strain
    rate: A's near-null space is B's)."""
    scaled = H.copy()
    scaled.diagonalScale(L=xi)
    HtXH = H.transposeMatMult(scaled)
    B = A.copy()
    B.axpy(1.0 / sigma, HtXH, structure=PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
    for mat in (scaled, HtXH):
        mat.destroy()
    ksp = velocity_solver(B, coordinates, ghosts)
    B.destroy()                  # the KSP keeps its reference
    return delassus_operator(H, ksp)
