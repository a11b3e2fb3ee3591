"""petgran's primal–dual interior point on (u, λ): problem (35) at once, no Cadoux loop.

With Bi = 0 < μ the law at a point is λ ∈ K_μ ⟂ γ̂ ∈ K_{1/μ}, γ̂ = γ + μ‖γ_T‖e_N
(Corollary 1).  Over Lorentz cones L = {x_0 ≥ ‖x_T‖}, with G = diag(μ, 1, …, 1)
and the norm of the De Saxcé shift as a conic variable t, (35) reads

    A u − Hᵀλ = l                                  (35a)
    y = Gλ,            y ∈ L  ⟺  λ ∈ K_μ
    Gν = ξ(γ + μ t e_N), ν ∈ L  ⟺  γ̂ ∈ K_{1/μ}        (γ = Hu + k, ξ the law's metric)
    z = (t, ξγ_T) ∈ L,  ζ ∈ L,  ζ_0 = 1
    y ∘ ν = 0,  z ∘ ζ = 0                            (Jordan products)

yᵀν = ξλᵀγ̂ is the law's complementarity, and zᵀζ = 0 with ‖ζ_T‖ ≤ 1 forces
t = ξ‖γ_T‖: the kink of the shift at rigid points (γ_T = 0) becomes a
complementarity, which the central path smooths.  Everything else is linear,
so Newton's method on the central path y ∘ ν = z ∘ ζ = τe (Mehrotra's
predictor–corrector, Nesterov–Todd scaling, as in CVXOPT's cone solvers)
converges where the nonsmooth reformulations stall.  Each step eliminates
the pointwise unknowns and solves one sparse system with A's sparsity,

    K = A + Hᵀ ξ G⁻¹ Q_y G⁻¹ Ĝ H,   Ĝ = I + μ e_N [0, bᵀ],

Q_y = W_y² the scaling of (y, ν) and b the linearised shift from that of
(z, ζ).  K is not symmetric (the shift): an LU factorisation (UMFPACK serial,
MUMPS on several ranks; prefix ``petgran_pd_``), with two steps of iterative
refinement on the whole linearised system (K's conditioning grows like 1/τ
at rigid points).  λ is not unique where W = HA⁻¹Hᵀ is rank deficient; the
central path picks one, u is unique.  Bi = 0 and μ > 0 only.
"""
import time

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from .. import options
from ..errors import ConvergenceError, InputError
from .cadoux import Progress

PREFIX = "petgran_pd_"
REFINEMENT = options.declare(PREFIX, "refinement", int, 2, "iterative refinement steps on the linearised "
                             "system per solve")
BOUNDARY_FRACTION = options.declare(PREFIX, "boundary_fraction", float, 0.99, "fraction of the step to the "
                                    "cone boundary taken, in (0, 1)")
SMALLEST_STEP = 1e-10        # a step this short means the iteration cannot go on (rounding)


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
        g_diag = np.ones((n, s))
        g_diag[:, 0] = mu
        e = np.zeros(s)
        e[0] = 1.0
        progress = Progress("primal-dual interior point", self.test)
        stats = progress.stats
        u, r1 = A.createVecs()
        lam, gamma = H.createVecs()[1], H.createVecs()[1]
        work_u, work_q = u.duplicate(), lam.duplicate()
        # start: u = A⁻¹l through K = A (D = 0), λ = 0, unit cone points, t inside its cone
        self._factor(np.zeros((n, s, s)))
        self.ksp.solve(l, u)
        lam.set(0.0)
        y, nu, zeta = (np.tile(e, (n, 1)) for _ in range(3))
        H.mult(u, gamma)
        gamma.axpy(1.0, k)
        g = gamma.array.reshape(n, s)
        t = xi * np.linalg.norm(g[:, 1:], axis=1) + 1.0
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
                if progress.done(it, residual):
                    break
                lam_b = lam.array.reshape(n, s)
                z = np.column_stack([t, xi[:, None] * g[:, 1:]])
                A.mult(u, r1)                                    # r1 = Au − Hᵀλ − l
                self.Ht.mult(lam, work_u)
                r1.axpy(-1.0, work_u)
                r1.axpy(-1.0, l)
                r2 = xi[:, None] * g - g_diag * nu
                r2[:, 0] += mu * t
                r3 = y - g_diag * lam_b
                r6 = 1.0 - zeta[:, 0]
                tau = self.comm.allreduce(float(np.sum(y * nu) + np.sum(z * zeta))) / count

                Wy, Wy_inv, vy = nesterov_todd(y, nu)
                Wz, Wz_inv, vz = nesterov_todd(z, zeta)
                Qy, Q = Wy @ Wy, Wz @ Wz
                QTT_inv = np.linalg.inv(Q[:, 1:, 1:])
                b = _mv(QTT_inv, Q[:, 1:, 0])                   # δt = c_t + bᵀ ξ δγ_T
                G_hat = np.broadcast_to(np.eye(s), (n, s, s)).copy()
                G_hat[:, 0, 1:] += mu[:, None] * b
                M_inv = Qy / (g_diag[:, :, None] * g_diag[:, None, :])     # G⁻¹ Q_y G⁻¹
                D = xi[:, None, None] * (M_inv @ G_hat)
                self._factor(D)

                def reduce(Ra, Rb, Rc, Rd, Re, Rf):
                    """The linearised system for right-hand sides R (see the module
                    docstring), pointwise unknowns eliminated: one K solve."""
                    ct = Re[:, 0] - Q[:, 0, 0] * Rf - np.sum(b * (Re[:, 1:] - Q[:, 1:, 0] * Rf[:, None]), axis=1)
                    Rb = Rb.copy()
                    Rb[:, 0] -= mu * ct
                    c = _mv(M_inv, Rb) + (Rd - Rc) / g_diag
                    work_q.array[:] = c.ravel()
                    self.Ht.mult(work_q, work_u)
                    work_u.axpy(1.0, Ra)
                    du = u.duplicate()
                    self.ksp.solve(work_u, du)
                    self._check_solve()
                    dg = mult_H(du)
                    dlam = c - _mv(D, dg)
                    dy = Rc + g_diag * dlam
                    dnu = (xi[:, None] * _mv(G_hat, dg) - Rb) / g_diag
                    dt = ct + np.sum(b * xi[:, None] * dg[:, 1:], axis=1)
                    dzeta = np.column_stack([Rf, _mv(QTT_inv, Re[:, 1:] - Q[:, 1:, 0] * Rf[:, None]
                                                     - xi[:, None] * dg[:, 1:])])
                    return [du, dlam, dy, dnu, dt, dzeta]

                def defect(R, d):
                    """R minus the linearised system applied to the step d."""
                    du, dlam, dy, dnu, dt, dzeta = d
                    dg = mult_H(du)
                    Ea = R[0].duplicate()
                    A.mult(du, Ea)
                    work_q.array[:] = dlam.ravel()
                    self.Ht.mult(work_q, work_u)
                    Ea.axpy(-1.0, work_u)
                    Ea.aypx(-1.0, R[0])
                    Eb = xi[:, None] * dg - g_diag * dnu
                    Eb[:, 0] += mu * dt
                    Ee = np.column_stack([dt, xi[:, None] * dg[:, 1:]]) + _mv(Q, dzeta)
                    return [Ea, R[1] - Eb, R[2] - (dy - g_diag * dlam), R[3] - (dy + _mv(Qy, dnu)),
                            R[4] - Ee, R[5] - dzeta[:, 0]]

                def newton_step(py, pz):
                    Ra = r1.copy()
                    Ra.scale(-1.0)
                    R = [Ra, -r2, -r3, py, pz, r6]
                    d = reduce(*R)
                    for _ in range(self.refinement):
                        E = defect(R, d)
                        correction = reduce(*E)
                        d[0].axpy(1.0, correction[0])
                        d[1:] = [x + c for x, c in zip(d[1:], correction[1:])]
                        E[0].destroy(), correction[0].destroy()
                    dz = np.column_stack([d[4], xi[:, None] * mult_H(d[0])[:, 1:]])
                    return d, dz

                def longest(d, dz):
                    return self._allmin(np.concatenate([step_to_boundary(y, d[2]), step_to_boundary(nu, d[3]),
                                                        step_to_boundary(z, dz), step_to_boundary(zeta, d[5])]))

                # predictor (affine scaling): v ∘ (W⁻¹δx + Wδz) = −v ∘ v
                d, dz = newton_step(_mv(Wy, -vy), _mv(Wz, -vz))
                a_aff = min(1.0, longest(d, dz))
                gap = (np.sum((y + a_aff * d[2]) * (nu + a_aff * d[3])) +
                       np.sum((z + a_aff * dz) * (zeta + a_aff * d[5])))
                sigma = (self.comm.allreduce(float(gap)) / count / tau) ** 3

                def corrector(W, W_inv, v, dx, dw):
                    rc = -_jordan(v, v) - _jordan(_mv(W_inv, dx), _mv(W, dw)) + sigma * tau * e
                    return _mv(W, _jordan_solve(v, rc))

                predicted = d
                d, dz = newton_step(corrector(Wy, Wy_inv, vy, predicted[2], predicted[3]),
                                    corrector(Wz, Wz_inv, vz, dz, predicted[5]))
                predicted[0].destroy()
                alpha = min(1.0, self.fraction * longest(d, dz))
                if not alpha > SMALLEST_STEP:
                    d[0].destroy()
                    raise progress.fail(f" (step {alpha:.1e} at complementarity {tau:.1e}: rounding limits the "
                                        "interior point here)", "loosen -petgran_tol")
                u.axpy(alpha, d[0])
                lam.array[:] += alpha * d[1].ravel()
                y += alpha * d[2]
                nu += alpha * d[3]
                t += alpha * d[4]
                zeta += alpha * d[5]
                d[0].destroy()
                stats.inner_iterations = self.factorisations
        finally:
            for vec in (r1, work_u, work_q):
                vec.destroy()
        if not stats.converged:
            raise progress.fail("", "raise -petgran_max_it or loosen -petgran_tol")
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
