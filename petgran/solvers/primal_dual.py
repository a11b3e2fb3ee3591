"""petgran's primal–dual interior point on (u, λ): problem (35) at once, no Cadoux loop.

With Bi = 0 < μ the law at a point (13, Corollary 1) is Coulomb's law with
the pressure as normal force: λ_N ≥ 0 ⟂ γ_N ≥ 0, and λ_T = −μλ_N γ_T/‖γ_T‖
where γ_T ≠ 0, ‖λ_T‖ ≤ μλ_N.  Over the Lorentz cone L = {x_0 ≥ ‖x_T‖}
it is a second-order-cone complementarity without the De Saxcé shift
(Kanno, Martins & Pinto da Costa 2006), with a free unknown t per point:

    A u − Hᵀλ = l                                   (35a)
    a = λ_N ≥ 0  ⟂  b = ξγ_N ≥ 0                      (γ = Hu + k, ξ the law's metric)
    y = (μλ_N, λ_T) ∈ L  ⟂  z = (t, ξγ_T) ∈ L          (y ∘ z = 0, the Jordan product)

y ∘ z = 0 puts both on the boundary when both are nonzero, so t = ξ‖γ_T‖
and λ_T ∥ −γ_T; y interior (‖λ_T‖ < μλ_N, rigid) forces γ_T = 0; a = 0
forces λ = 0.  Newton's method on the central path ab = τ, y ∘ z = τe
(Mehrotra's predictor–corrector, Nesterov–Todd scaling for L, as in
CVXOPT's cone solvers) eliminates the pointwise unknowns and solves one
sparse system with A's sparsity per step,

    K = A + Hᵀ D H,   δλ = c − D δγ  (D: one s × s block per point),

not symmetric (the friction bound μλ_N couples λ_N into the tangential
rows: the law is not monotone), so an LU factorisation (UMFPACK serial,
MUMPS on several ranks; prefix ``petgran_pd_``), with iterative refinement
on (35a) (K's conditioning grows like 1/τ at rigid points).  λ is not unique
where W = HA⁻¹Hᵀ is rank deficient; the central path picks one, u is
unique.  Bi = 0 and μ > 0 only.  Measured limits (bench/primal_dual): the
iteration stalls near FB 1e-4 on silo Mesh 2 (K nearly singular at a point
where flowing material meets free material) and near 0.15 at μ ≥ 0.9.
"""
import time

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from .. import options
from ..errors import ConvergenceError, InputError
from .cadoux import Progress

PREFIX = "petgran_pd_"
REFINEMENT = options.declare(PREFIX, "refinement", int, 2, "iterative refinement steps on (35a) per linear solve")
BOUNDARY_FRACTION = options.declare(PREFIX, "boundary_fraction", float, 0.99, "fraction of the step to the "
                                    "cone boundary taken, in (0, 1)")
SMALLEST_STEP = 1e-10        # a step this short means the iteration cannot go on
ADVICE = ("loosen -petgran_tol; on fine meshes and at large mu this method stalls (bench/primal_dual/notes.md): "
          "the default solver, or -petgran_solver interior_point for nearly rigid flows")


def _mv(M, x):
    return np.einsum("nij,nj->ni", M, x)


def _jordan(x, y):
    """x ∘ y = (xᵀy, x_0 y_T + y_0 x_T) per row."""
    return np.column_stack([np.sum(x * y, axis=1), x[:, :1] * y[:, 1:] + y[:, :1] * x[:, 1:]])


def _jordan_solve(v, r):
    """q with v ∘ q = r per row (v ∈ int L)."""
    det = _det(v)
    q0 = (v[:, 0] * r[:, 0] - np.sum(v[:, 1:] * r[:, 1:], axis=1)) / det
    return np.column_stack([q0, (r[:, 1:] - q0[:, None] * v[:, 1:]) / v[:, :1]])


def _det(x):
    """x_0² − ‖x_T‖², factored (no cancellation near the boundary)."""
    norm = np.linalg.norm(x[:, 1:], axis=1)
    return (x[:, 0] - norm) * (x[:, 0] + norm)


def nesterov_todd(x, z):
    """The NT scaling W of pairs x, z ∈ int L (rows): W⁻¹x = Wz = v.
    Returns W, W⁻¹ (n, m, m) and v (CVXOPT's cone solvers, §4)."""
    n, m = x.shape
    det_x, det_z = _det(x), _det(z)
    xb, zb = x / np.sqrt(det_x)[:, None], z / np.sqrt(det_z)[:, None]
    gamma = np.sqrt((1.0 + np.sum(xb * zb, axis=1)) / 2.0)
    w = xb.copy()
    w[:, 0] += zb[:, 0]
    w[:, 1:] -= zb[:, 1:]
    w /= (2.0 * gamma)[:, None]
    eta = (det_x / det_z) ** 0.25
    w0, wt = w[:, 0], w[:, 1:]
    W = np.empty((n, m, m))
    W[:, 0, 0], W[:, 0, 1:], W[:, 1:, 0] = w0, wt, wt
    W[:, 1:, 1:] = np.eye(m - 1) + wt[:, :, None] * wt[:, None, :] / (1.0 + w0)[:, None, None]
    W_inv = W.copy()
    W_inv[:, 0, 1:] *= -1.0
    W_inv[:, 1:, 0] *= -1.0
    W *= eta[:, None, None]
    W_inv /= eta[:, None, None]
    return W, W_inv, _mv(W, z)


def step_to_boundary(x, d):
    """Largest α with x + αd ∈ L for every row (x ∈ int L): the first
    positive root of det(x + αd) = aα² + 2bα + c; inf if none."""
    a = _det(d)
    b = x[:, 0] * d[:, 0] - np.sum(x[:, 1:] * d[:, 1:], axis=1)
    c = _det(x)
    disc = b * b - a * c
    root = np.sqrt(np.maximum(disc, 0.0))
    alpha = np.full(len(x), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for denominator in (-b - root, -b + root):          # roots c / (−b ∓ √disc), cancellation-free
            r = c / denominator
            hit = (disc >= 0) & (r > 0) & np.isfinite(r)
            alpha = np.where(hit, np.minimum(alpha, r), alpha)
    return alpha


def _nonnegative_step(x, d):
    """Largest α with x + αd ≥ 0 per entry (x > 0)."""
    with np.errstate(divide="ignore"):
        return np.where(d < 0, -x / np.where(d < 0, d, -1.0), np.inf)


def inside_step(alpha, scalars, scalar_steps, cones, cone_steps, comm):
    """α, halved until every iterate x + αd is strictly inside its cone as
    computed in floating point (scalars > 0; cone rows x_0 > 0 and det > 0,
    the det whose root the NT scaling takes), on every rank; 0 if none is.
    Near τ ~ 1e-12 a fraction of the step to the boundary can round onto it."""
    for _ in range(60):
        moved = [x + alpha * d for x, d in zip(cones, cone_steps)]
        inside = all(np.all(x + alpha * d > 0) for x, d in zip(scalars, scalar_steps)) and all(
            np.all((x[:, 0] > 0) & (_det(x) > 0)) for x in moved)
        if comm.allreduce(bool(inside), op=MPI.LAND):
            return alpha
        alpha *= 0.5
    return 0.0


def _pointwise_step(theta, xi, mu, Q, P_a, P_y, dg):
    """δλ, δt of every point from its linearised equations, given δγ:
    δλ_N + θ ξδγ_N = P_a (θ = a/b) and Gδλ + Q (δt, ξδγ_T) = P_y (Q = W²)."""
    dlam = np.empty_like(dg)
    dlam[:, 0] = P_a - theta * xi * dg[:, 0]
    xi_gt = xi[:, None] * dg[:, 1:]
    dt = (P_y[:, 0] - mu * dlam[:, 0] - np.sum(Q[:, 0, 1:] * xi_gt, axis=1)) / Q[:, 0, 0]
    dlam[:, 1:] = P_y[:, 1:] - Q[:, 1:, 0] * dt[:, None] - _mv(Q[:, 1:, 1:], xi_gt)
    return dlam, dt


class PrimalDualSolver:
    """Set up once over the distributed A, H (PETSc), the law at the owned
    points and a :class:`..cadoux.StoppingTest`; :meth:`solve` per (l, k)."""

    def __init__(self, A, H, law, test, stress_size):
        if not law.fb_defined:
            raise InputError("-petgran_solver primal_dual needs Bi = 0 and mu > 0 at every point "
                             "(the Fischer-Burmeister form of the law); use -petgran_solver projected_gradient")
        self.A, self.H, self.law, self.test = A, H, law, test
        self.comm = law.comm
        self.refinement = options.read(REFINEMENT)
        self.fraction = options.read(BOUNDARY_FRACTION)
        if self.refinement < 0 or not 0.0 < self.fraction < 1.0:
            raise InputError(f"need -{PREFIX}refinement >= 0 and -{PREFIX}boundary_fraction in (0, 1), got "
                             f"{self.refinement} and {self.fraction:g}")
        self.Ht = H.transpose(PETSc.Mat())
        self.s = stress_size
        self._block_pattern()
        self.K = self.DH = self.HtDH = None
        self.ksp = PETSc.KSP().create(comm=A.getComm())
        self.ksp.setOptionsPrefix(PREFIX)
        self.ksp.setType(PETSc.KSP.Type.PREONLY)
        pc = self.ksp.getPC()
        pc.setType(PETSc.PC.Type.LU)
        # UMFPACK serial, MUMPS distributed, unless the command line names one
        pc.setFactorSolverType("umfpack" if A.getComm().getSize() == 1 else "mumps")
        self.ksp.setFromOptions()
        self.factorisations = 0

    def _block_pattern(self):
        """CSR pattern of a block-diagonal stress matrix over the owned points."""
        n, s = self.law.n, self.s
        start = self.H.getOwnershipRange()[0]
        self.indptr = np.arange(0, n * s * s + 1, s, dtype=PETSc.IntType)
        self.indices = (start + (np.arange(n * s) // s * s)[:, None] + np.arange(s)).ravel().astype(PETSc.IntType)

    def _factor(self, D):
        """K = A + Hᵀ D H (D: (n, s, s) blocks) and its LU factorisation;
        after the first call the products and K keep their patterns."""
        size = self.H.getSizes()[0]
        Dm = PETSc.Mat().createAIJWithArrays(size=(size, size), csr=(self.indptr, self.indices, D.ravel()),
                                             comm=self.A.getComm())
        if self.K is None:
            self.DH = Dm.matMult(self.H)
            self.HtDH = self.Ht.matMult(self.DH)
            self.K = self.A.copy()
            self.K.axpy(1.0, self.HtDH, structure=PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
        else:
            Dm.matMult(self.H, result=self.DH)
            self.Ht.matMult(self.DH, result=self.HtDH)
            self.A.copy(self.K, structure=PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)
            self.K.axpy(1.0, self.HtDH, structure=PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)
        Dm.destroy()
        self.ksp.setOperators(self.K)
        self.ksp.setUp()
        self.factorisations += 1

    def _allmin(self, values):
        return self.comm.allreduce(float(np.min(values, initial=np.inf)), op=MPI.MIN)

    def solve(self, l, k):
        """Solve (35) for the load l and lift k (PETSc Vecs) from a cold start.
        Returns (stats, u, λ, γ) as Vecs; raises ConvergenceError."""
        law, H, A = self.law, self.H, self.A
        n, s = law.n, self.s
        xi, mu = law.xi, law.mu
        e = np.zeros(s)
        e[0] = 1.0
        progress = Progress("primal-dual interior point", self.test)
        stats = progress.stats
        factorisations = self.factorisations
        u, r1 = A.createVecs()
        lam = H.createVecs()[1]
        gamma = lam.duplicate()
        work_u, work_q = u.duplicate(), lam.duplicate()
        # start: u = A⁻¹l through K = A (D = 0), λ = 0, unit cone points, t above ‖ξγ_T‖
        self._factor(np.zeros((n, s, s)))
        self.ksp.solve(l, u)
        lam.set(0.0)
        H.mult(u, gamma)
        gamma.axpy(1.0, k)
        g = gamma.array.reshape(n, s)
        t = xi * np.linalg.norm(g[:, 1:], axis=1) + 1.0
        a, b = np.ones(n), np.ones(n)
        y, z = np.tile(e, (n, 1)), np.tile(e, (n, 1))
        count = self.comm.allreduce(2 * n)

        def mult_H(du):
            H.mult(du, work_q)
            return work_q.array.reshape(n, s).copy()

        try:
            for it in range(self.test.max_it + 1):
                H.mult(u, gamma)
                gamma.axpy(1.0, k)
                g = gamma.array.reshape(n, s)
                residual = law.residual(self.test.kind, lam, gamma)
                if not np.isfinite(residual):
                    raise progress.fail(f" (a non-finite iterate at iteration {it})", ADVICE)
                if progress.done(it, residual):
                    break
                lam_b = lam.array.reshape(n, s)
                A.mult(u, r1)                                    # r1 = Au − Hᵀλ − l
                self.Ht.mult(lam, work_u)
                r1.axpy(-1.0, work_u)
                r1.axpy(-1.0, l)
                # residuals of the cone variables' definitions: a = λ_N, b = ξγ_N, y = Gλ, z = (t, ξγ_T)
                r_a = a - lam_b[:, 0]
                r_b = b - xi * g[:, 0]
                r_y = y.copy()
                r_y[:, 0] -= mu * lam_b[:, 0]
                r_y[:, 1:] -= lam_b[:, 1:]
                r_z = z.copy()
                r_z[:, 0] -= t
                r_z[:, 1:] -= xi[:, None] * g[:, 1:]
                tau = self.comm.allreduce(float(np.sum(a * b) + np.sum(y * z))) / count
                W, W_inv, v = nesterov_todd(y, z)
                Q = W @ W
                theta = a / b

                def pointwise(P_a, P_y, dg):
                    return _pointwise_step(theta, xi, mu, Q, P_a, P_y, dg)

                # δλ = c − D δγ is affine in δγ: D column by column
                zero = np.zeros((n, s))
                c0, _ = pointwise(np.zeros(n), zero, zero)
                D = np.empty((n, s, s))
                for j in range(s):
                    unit = zero.copy()
                    unit[:, j] = 1.0
                    D[:, :, j] = c0 - pointwise(np.zeros(n), zero, unit)[0]
                self._factor(D)

                def newton_step(p_a, p_y):
                    P_a = p_a + r_a + theta * r_b
                    P_y = p_y + r_y + _mv(Q, r_z)
                    c, _ = pointwise(P_a, P_y, zero)
                    du = u.duplicate()
                    rhs = r1.copy()
                    rhs.scale(-1.0)
                    work_q.array[:] = c.ravel()
                    self.Ht.mult(work_q, work_u)
                    work_u.axpy(1.0, rhs)
                    self.ksp.solve(work_u, du)
                    self._check_solve()
                    correction, defect = du.duplicate(), du.duplicate()
                    for _ in range(self.refinement):      # on (35a): the pointwise equations are exact
                        dg = mult_H(du)
                        dlam, _ = pointwise(P_a, P_y, dg)
                        A.mult(du, work_u)
                        work_q.array[:] = dlam.ravel()
                        self.Ht.mult(work_q, defect)
                        defect.aypx(-1.0, work_u)          # Aδu − Hᵀδλ
                        defect.aypx(-1.0, rhs)             # rhs − (Aδu − Hᵀδλ)
                        self.ksp.solve(defect, correction)
                        du.axpy(1.0, correction)
                    for vec in (correction, defect, rhs):
                        vec.destroy()
                    dg = mult_H(du)
                    dlam, dt = pointwise(P_a, P_y, dg)
                    da = dlam[:, 0] - r_a
                    db = xi * dg[:, 0] - r_b
                    dy = np.column_stack([mu * dlam[:, 0], dlam[:, 1:]]) - r_y
                    dz = np.column_stack([dt, xi[:, None] * dg[:, 1:]]) - r_z
                    return du, dlam, dt, da, db, dy, dz

                def longest(d):
                    _, _, _, da, db, dy, dz = d
                    return self._allmin(np.concatenate([_nonnegative_step(a, da), _nonnegative_step(b, db),
                                                        step_to_boundary(y, dy), step_to_boundary(z, dz)]))

                # predictor (affine scaling), then Mehrotra's corrector
                d = newton_step(-a, _mv(W, -v))
                a_aff = min(1.0, longest(d))
                _, _, _, da, db, dy, dz = d
                gap = np.sum((a + a_aff * da) * (b + a_aff * db)) + np.sum((y + a_aff * dy) * (z + a_aff * dz))
                sigma = (self.comm.allreduce(float(gap)) / count / tau) ** 3
                rc_a = (-a * b - da * db + sigma * tau) / b
                rc = -_jordan(v, v) - _jordan(_mv(W_inv, dy), _mv(W, dz)) + sigma * tau * e
                d[0].destroy()
                d = newton_step(rc_a, _mv(W, _jordan_solve(v, rc)))
                alpha = min(1.0, self.fraction * longest(d))
                du, dlam, dt, da, db, dy, dz = d
                alpha = inside_step(alpha, [a, b], [da, db], [y, z], [dy, dz], self.comm)
                if not alpha > SMALLEST_STEP:
                    du.destroy()
                    raise progress.fail(f" (step {alpha:.1e} at complementarity {tau:.1e}: the Newton direction "
                                        "cannot move)", ADVICE)
                u.axpy(alpha, du)
                lam.array[:] += alpha * dlam.ravel()
                t += alpha * dt
                a += alpha * da
                b += alpha * db
                y += alpha * dy
                z += alpha * dz
                du.destroy()
        finally:
            for vec in (r1, work_u, work_q):
                vec.destroy()
        stats.inner_iterations = self.factorisations - factorisations      # this solve's
        if not stats.converged:
            raise progress.fail("", ADVICE)
        return stats, u, lam, gamma

    def _check_solve(self):
        reason = self.ksp.getConvergedReason()
        if reason < 0:
            raise ConvergenceError(f"primal-dual linear solve (-{PREFIX}) failed: "
                                   f"{options.reason_name(PETSc.KSP.ConvergedReason, reason)}")

    def destroy(self):
        for obj in (self.ksp, self.K, self.DH, self.HtDH, self.Ht):
            if obj is not None:
                obj.destroy()
