"""petgran's primal–dual interior point on (u, λ), in two forms (-petgran_pd_form).

With Bi = 0 < μ the law at a point (13, Corollary 1) is Coulomb's law with
the pressure as normal force: λ_N ≥ 0 ⟂ γ_N ≥ 0, and λ_T = −μλ_N γ_T/‖γ_T‖
where γ_T ≠ 0, ‖λ_T‖ ≤ μλ_N.  The **Coulomb form** (default below μ 0.9) solves
problem (35) at once, no Cadoux loop: over the Lorentz cone L = {x_0 ≥
‖x_T‖} the law is a second-order-cone complementarity without the De Saxcé
shift (Kanno, Martins & Pinto da Costa 2006), with a free unknown t per point:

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
rows: the law is not monotone), so an LU factorisation (MUMPS, serial or
distributed; prefix ``petgran_pd_``), or, for continuous stress (P2-P1),
the sparser augmented system on (δu, δλ) (-petgran_pd_system,
:mod:`.newton_system`); iterative refinement on (35a) is
an option (K's conditioning grows like 1/τ at rigid points, yet the
corrections measured 1e-14–1e-6 of δu and changed no run, notes §21).  λ is not unique
where W = HA⁻¹Hᵀ is rank deficient; the central path picks one, u is
unique.  Measured limits (bench/primal_dual): the iteration stalls above a μ
that falls as the mesh is refined (silo: 0.57, 0.44, 0.36, 0.225 on Meshes 1-4; K
nearly singular at sliding points, notes §6, §19, §24) and near 0.15 at μ ≥ 0.9.

The **Cadoux form** is Alg. 1 (the fixed point s ← μ‖γ_T‖, mixed as in the
dual loop) around the same interior point on the convex SOCQP (37) at each
frozen shift, y = (μλ_N, λ_T) ⟂ z = (ξ(γ_N + s)/μ, ξγ_T): one cone pair per
point, D symmetric positive definite, a Cholesky factorisation (CHOLMOD
serial, MUMPS on several ranks), each SOCQP solved from a cold start to
-petgran_pd_inner_gap (a looser inner solve spoils the fixed point at μ = 1).
It is Clarabel's Alg. 3 (:mod:`.interior_point`) with petgran's linear
algebra, distributed: nearly rigid flows (the silo at μ = 1) converge in two
iterations; at μ = 0.5 the fixed point is linear and the Coulomb form faster;
between (silo μ 0.6–0.8, or 0.9 on Mesh 3) it stagnates (the shift map's Jacobian has
eigenvalues of real part above 1 there, notes §19).  It is the default
form where μ ≥ RIGID_FRICTION at every point.
Coulomb's law (Bi = 0 < μ) and friction with cohesion (μ > 0, Bi > 0 at
every point: the yield set K_μ plus the Bi disc, one more cone pair per
point) in both forms, Bingham's (μ = 0 < Bi) in the Coulomb form; their
pairs and per-point linearisations are :mod:`.point_laws`.
"""
import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from .. import options
from ..errors import ConvergenceError, InputError
from . import lorentz
from .cadoux import Progress, shift_mixing
from .lorentz import det, jordan, jordan_solve, mv, nesterov_todd, nonnegative_step, step_to_boundary
from .newton_system import AugmentedSystem, NotPositiveDefinite, ReducedSystem, nonzeros
from .point_laws import CohesivePoints, CoulombPoints, ShiftedCohesivePoints, ShiftedPoints

PREFIX = "petgran_pd_"
REFINEMENT = options.declare(PREFIX, "refinement", int, 0, "iterative refinement steps on (35a) per linear solve",
                             shown_default="0 (1 with the augmented -petgran_pd_system)")
BOUNDARY_FRACTION = options.declare(PREFIX, "boundary_fraction", float, 0.99, "fraction of the step to the "
                                    "cone boundary taken, in (0, 1)")
FORMS = ("coulomb", "cadoux")
RIGID_FRICTION = 0.9         # the Cadoux form by default where mu >= this (and Bi = 0) at every point (robustness.md)
FORM = options.declare(PREFIX, "form", str, FORMS[0], "coulomb: problem (35) at once; cadoux: the fixed point on "
                       "the De Saxce shift (Alg. 1) around the convex SOCQP at each shift", FORMS,
                       shown_default=f"cadoux where mu >= {RIGID_FRICTION:g} and Bi = 0 at every point, else coulomb")
INNER_GAP = options.declare(PREFIX, "inner_gap", float, 1e-14, "cadoux form: each SOCQP solved to this mean "
                            "complementarity (stress units squared) and fraction of its start's infeasibility")
SYSTEMS = ("reduced", "augmented")
SYSTEM = options.declare(PREFIX, "system", str, SYSTEMS[0], "the step's linear system: reduced, K = A + HᵀDH "
                         "(velocity); augmented, [[A, −Hᵀ], [H, D⁻¹]] (velocity and stress: sparser where the "
                         "stress is continuous, singular where it has more components than the velocity)", SYSTEMS,
                         shown_default="augmented where the stress has fewer components than the velocity dofs and "
                         "HᵀH more than twice A's nonzeros (P2-P1), else reduced")
INNER_MAX_IT = 200           # interior-point iterations of one SOCQP solve
INNER_FLOOR, INNER_WINDOW = 1e-10, 5    # a SOCQP solve that stalls below the floor ends there (_solved)
SMALLEST_STEP = 1e-10        # a step this short means the iteration cannot go on
ADVICE = ("loosen -petgran_tol; measured stalls (bench/primal_dual/limits.md, friction.md): the Coulomb form above "
          "a mu that falls as the mesh is refined (the silo: 0.57, 0.44, 0.36, 0.225 on Meshes 1-4) and at mu >= 0.9, "
          "the Cadoux form between mu 0.6 and 0.8; the other -petgran_pd_form, the P2-P1 pair (the silo's Mesh 1: "
          "to mu 0.72), or -petgran_solver projected_gradient at a looser tolerance")


def inside_step(alpha, scalars, scalar_steps, cones, cone_steps, comm):
    """α, halved until every iterate x + αd is strictly inside its cone as
    computed in floating point (scalars > 0; cone rows x_0 > 0 and det > 0,
    the det whose root the NT scaling takes), on every rank; 0 if none is.
    Near τ ~ 1e-12 a fraction of the step to the boundary can round onto it."""
    for _ in range(60):
        moved = [x + alpha * d for x, d in zip(cones, cone_steps)]
        inside = all(np.all(x + alpha * d > 0) for x, d in zip(scalars, scalar_steps)) and all(
            np.all((x[:, 0] > 0) & (det(x) > 0)) for x in moved)
        if comm.allreduce(bool(inside), op=MPI.LAND):
            return alpha
        alpha *= 0.5
    return 0.0


def _everywhere(law, flags):
    return law.comm.allreduce(bool(np.all(flags)), op=MPI.LAND)


def accepts(law):
    """Whether the Coulomb form takes the law: one law at every point,
    Coulomb's (Bi = 0 < μ), Bingham's (μ = 0 < Bi) or both (μ > 0, Bi > 0)."""
    mu, bi = law.mu > 0, law.bi > 0
    return _everywhere(law, mu != bi) or _everywhere(law, mu & bi)


class PrimalDualSolver:
    """Set up once over the distributed A, H (PETSc), the law at the owned
    points and a :class:`..cadoux.StoppingTest`; :meth:`solve` per (l, k).
    ``form`` (-petgran_pd_form): ``coulomb``, (35) at once; ``cadoux``,
    Alg. 1's fixed point on the shift around the convex SOCQP at each shift,
    each solved to a complementarity below -petgran_pd_inner_gap (the
    default where μ ≥ RIGID_FRICTION at every point)."""

    def __init__(self, A, H, law, test, stress_size):
        self.A, self.H, self.law, self.test = A, H, law, test
        self.comm = law.comm
        lorentz.compile_all()           # (or read from numba's cache) in the set-up, not in the first solve
        # nearly rigid flows (silo μ ≥ 0.9) converge in the Cadoux form, where the Coulomb form stalls
        frictional = _everywhere(law, (law.mu > 0) & (law.bi == 0))
        self.form = options.read(FORM, default="cadoux" if frictional and _everywhere(law, law.mu >= RIGID_FRICTION)
                                 else "coulomb")
        if not accepts(law):
            raise InputError("-petgran_solver primal_dual needs one law at every point: mu > 0 = Bi (Coulomb), "
                             "mu = 0 < Bi (Bingham) or mu > 0, Bi > 0 at all; use -petgran_solver "
                             "projected_gradient")
        if self.form == "cadoux" and not _everywhere(law, law.mu > 0):
            raise InputError("-petgran_pd_form cadoux needs mu > 0 at every point (the shift's cone "
                             "K_1/mu); mu = 0 (Bingham) converges with -petgran_pd_form coulomb")
        self.cohesive = _everywhere(law, (law.mu > 0) & (law.bi > 0))
        self.Ht = H.transpose(PETSc.Mat())
        self.s = stress_size
        given = PETSc.Options().hasName(SYSTEM.full)           # (the default costs one HᵀH product)
        system = options.read(SYSTEM, default=None if given else self._default_system())
        # the augmented system's LU pivots across the scales of D⁻¹ (τ to 1/τ): one refinement step brings its
        # iterates back to the reduced system's (notes §25)
        self.refinement = options.read(REFINEMENT, default=1 if system == "augmented" else 0)
        self.fraction = options.read(BOUNDARY_FRACTION)
        self.inner_gap = options.read(INNER_GAP)
        if self.refinement < 0 or not 0.0 < self.fraction < 1.0 or not self.inner_gap > 0:
            raise InputError(f"need -{PREFIX}refinement >= 0, -{PREFIX}boundary_fraction in (0, 1) and "
                             f"-{PREFIX}inner_gap > 0, got {self.refinement}, {self.fraction:g} and "
                             f"{self.inner_gap:g}")
        # K is SPD in the Cadoux form (Cholesky), not in the Coulomb form (LU)
        self.system = (AugmentedSystem(A, H, self.Ht, law.n, stress_size, PREFIX) if system == "augmented" else
                       ReducedSystem(A, H, self.Ht, law.n, stress_size, PREFIX, cholesky=self.form == "cadoux"))

    def _default_system(self):
        """augmented where the stress has fewer components than the velocity
        dofs and HᵀH more than twice A's nonzeros (P2-P1), else reduced."""
        product = self.Ht.matMult(self.H)
        dense = nonzeros(product) > 2 * nonzeros(self.A)
        product.destroy()
        sparse_stress = self.H.getSize()[0] < self.A.getSize()[0]
        return "augmented" if sparse_stress and dense else "reduced"

    def _allmin(self, values):
        return self.comm.allreduce(float(np.min(values, initial=np.inf)), op=MPI.MIN)

    def solve(self, l, k):
        """Solve (35) for the load l and lift k (PETSc Vecs) from a cold start
        (each inner solve of the Cadoux form too).  Returns (stats, u, λ, γ)
        as Vecs; raises ConvergenceError."""
        if self.form == "coulomb":
            progress = Progress("primal-dual interior point", self.test)
            factorisations = self.system.factorisations
            points = (CohesivePoints if self.cohesive else CoulombPoints)(self.law.xi, self.law.mu, self.law.bi)
            start = self._free_velocity(l)
            try:
                u, lam, gamma = self._interior_point(l, k, points, progress, start)
            finally:
                start.destroy()
        else:
            progress, factorisations, (u, lam, gamma) = self._cadoux(l, k)
        stats = progress.stats
        stats.inner_iterations = self.system.factorisations - factorisations      # this solve's
        if not stats.converged:
            for vec in (u, lam, gamma):
                vec.destroy()
            raise progress.fail("", ADVICE if progress.stagnated else f"raise -petgran_max_it, or {ADVICE}")
        return stats, u, lam, gamma

    def _cadoux(self, l, k):
        """Alg. 1: s ← μ‖γ_T‖ mixed as in the dual loop (-petgran_relaxation,
        -petgran_anderson_depth), (u, λ) ← the SOCQP's solution at s."""
        law = self.law
        progress = Progress("interior-point Cadoux loop", self.test)
        factorisations = self.system.factorisations
        mixing = shift_mixing(self.comm)()
        shift = np.zeros(law.n)
        u = lam = gamma = None
        start = self._free_velocity(l)
        try:
            for it in range(self.test.max_it + 1):
                if it > 0:
                    if progress.done(it, law.residual(self.test.kind, lam, gamma)):
                        break
                    shift = mixing.update(shift, law.shift(gamma)[:, 0])
                    for vec in (u, lam, gamma):
                        vec.destroy()
                points = (ShiftedCohesivePoints(law.xi, law.mu, law.bi, shift) if self.cohesive else
                          ShiftedPoints(law.xi, law.mu, shift))
                u, lam, gamma = self._interior_point(l, k, points, None, start)
        finally:
            start.destroy()
        return progress, factorisations, (u, lam, gamma)

    def _free_velocity(self, l):
        """u = A⁻¹l, where every interior point starts (each SOCQP of a
        Cadoux-form solve: one factorisation for them all)."""
        u = self.A.createVecs()[0]
        self.system.free_velocity(l, u)
        return u

    def _interior_point(self, l, k, points, progress, start):
        """Mehrotra's predictor–corrector on the pairs of ``points`` from a
        cold start at u = ``start`` (:meth:`_free_velocity`), λ = 0; with
        ``progress``, until its stopping test on (λ, γ)
        passes, else until the mean complementarity and the fraction of the
        start's infeasibility left are below -petgran_pd_inner_gap."""
        law, H, A = self.law, self.H, self.A
        n, s = law.n, self.s
        e = np.eye(s)[0]
        u, r1 = start.copy(), start.duplicate()
        lam = H.createVecs()[1]
        gamma = lam.duplicate()
        work_u, work_q = u.duplicate(), lam.duplicate()
        # start: u = A⁻¹l, λ = 0, unit cone points
        lam.set(0.0)
        H.mult(u, gamma)
        gamma.axpy(1.0, k)
        a, b, y, z = points.start(gamma.array.reshape(n, s))
        count = self.comm.allreduce(points.pairs * n)
        infeasible = 1.0                 # the fraction of the start's infeasibility left: Π (1 − α)
        taus = []
        name = progress.name if progress else "interior point at a frozen shift"

        def fail(reason):
            if progress:
                return progress.fail(reason, ADVICE)
            return ConvergenceError(f"{name} did not converge{reason}; {ADVICE}")

        def mult_H(du):
            H.mult(du, work_q)
            return work_q.array.reshape(n, s).copy()

        try:
            for it in range(INNER_MAX_IT if progress is None else self.test.max_it + 1):
                H.mult(u, gamma)
                gamma.axpy(1.0, k)
                g = gamma.array.reshape(n, s)
                tau = self.comm.allreduce(float(np.sum(a * b) + np.sum(y * z))) / count
                if progress:
                    residual = law.residual(self.test.kind, lam, gamma)
                    if not np.isfinite(residual):
                        raise fail(f" (a non-finite iterate at iteration {it})")
                    if progress.done(it, residual):
                        break
                elif self._solved(taus, tau, infeasible):
                    break
                # a SOCQP solve (no progress test) below the floor goes as far as floating point takes it:
                # a failed Cholesky or a collapsed step ends it there (see _solved)
                at_floor = progress is None and max(tau, infeasible) <= INNER_FLOOR
                lam_b = lam.array.reshape(n, s)
                A.mult(u, r1)                                    # r1 = Au − Hᵀλ − l
                self.Ht.mult(lam, work_u)
                r1.axpy(-1.0, work_u)
                r1.axpy(-1.0, l)
                r = points.definitions(lam_b, g, a, b, y, z)
                r_a, r_b, r_y, r_z = r
                W, W_inv, Q, v = nesterov_todd(y, z)
                theta = a / b

                def pointwise(P_a, P_y, dg):
                    return points.pointwise(theta, Q, P_a, P_y, dg)

                # δλ = c − D δγ, every point law linear in (P_a, P_y, δγ): D column by column
                zero, none, cones = np.zeros((n, s)), np.zeros(len(a)), np.zeros_like(y)
                D = np.empty((n, s, s))
                for j in range(s):
                    unit = zero.copy()
                    unit[:, j] = 1.0
                    D[:, :, j] = -pointwise(none, cones, unit)[0]
                try:
                    self.system.factor(D)
                except NotPositiveDefinite as err:
                    if at_floor:
                        break
                    raise fail(f" ({err} at complementarity {tau:.1e})") from None

                def newton_step(p_a, p_y):
                    P_a = p_a + r_a + theta * r_b
                    P_y = p_y + r_y + mv(Q, r_z)
                    c, _ = pointwise(P_a, P_y, zero)
                    du = u.duplicate()
                    rhs = r1.copy()
                    rhs.scale(-1.0)
                    self.system.solve(rhs, c, du)
                    correction, defect = du.duplicate(), du.duplicate()
                    for _ in range(self.refinement):      # on (35a): the pointwise equations are exact
                        dg = mult_H(du)
                        dlam, _ = pointwise(P_a, P_y, dg)
                        A.mult(du, work_u)
                        work_q.array[:] = dlam.ravel()
                        self.Ht.mult(work_q, defect)
                        defect.aypx(-1.0, work_u)          # Aδu − Hᵀδλ
                        defect.aypx(-1.0, rhs)             # rhs − (Aδu − Hᵀδλ)
                        self.system.solve(defect, None, correction)
                        du.axpy(1.0, correction)
                    for vec in (correction, defect, rhs):
                        vec.destroy()
                    dg = mult_H(du)
                    dlam, dt = pointwise(P_a, P_y, dg)
                    return (du, dlam, dt) + points.directions(dlam, dt, dg, r)

                def longest(d):
                    _, _, _, da, db, dy, dz = d
                    return self._allmin(np.concatenate([nonnegative_step(a, da), nonnegative_step(b, db),
                                                        step_to_boundary(y, dy), step_to_boundary(z, dz)]))

                # predictor (affine scaling), then Mehrotra's corrector
                d = newton_step(-a, mv(W, -v))
                a_aff = min(1.0, longest(d))
                _, _, _, da, db, dy, dz = d
                gap = np.sum((a + a_aff * da) * (b + a_aff * db)) + np.sum((y + a_aff * dy) * (z + a_aff * dz))
                sigma = (self.comm.allreduce(float(gap)) / count / tau) ** 3
                rc_a = (-a * b - da * db + sigma * tau) / b
                rc = -jordan(v, v) - jordan(mv(W_inv, dy), mv(W, dz)) + sigma * tau * e
                d[0].destroy()
                d = newton_step(rc_a, mv(W, jordan_solve(v, rc)))
                alpha = min(1.0, self.fraction * longest(d))
                du, dlam, dt, da, db, dy, dz = d
                alpha = inside_step(alpha, [a, b], [da, db], [y, z], [dy, dz], self.comm)
                if not alpha > SMALLEST_STEP:
                    du.destroy()
                    if at_floor:
                        break
                    raise fail(f" (step {alpha:.1e} at complementarity {tau:.1e}: the Newton direction "
                               "cannot move)")
                u.axpy(alpha, du)
                lam.array[:] += alpha * dlam.ravel()
                points.move(alpha, dt)
                a += alpha * da
                b += alpha * db
                y += alpha * dy
                z += alpha * dz
                infeasible *= 1.0 - alpha
                du.destroy()
            else:
                if progress is None:
                    raise fail(f" (complementarity {tau:.1e} > -{PREFIX}inner_gap after {it + 1} iterations)")
        except BaseException:
            for vec in (u, lam, gamma):
                vec.destroy()
            raise
        finally:
            for vec in (r1, work_u, work_q):
                vec.destroy()
        return u, lam, gamma

    def _solved(self, taus, tau, infeasible):
        """Whether a SOCQP solve (the Cadoux form) is done: the mean
        complementarity τ and the infeasibility left below -petgran_pd_inner_gap,
        or both below INNER_FLOOR and τ not halved in INNER_WINDOW iterations
        (the factorisation's rounding: τ stops near 5e-14 at μ = 0.5)."""
        taus.append(tau)
        if infeasible <= self.inner_gap and tau <= self.inner_gap:
            return True
        return (max(tau, infeasible) <= INNER_FLOOR and len(taus) > INNER_WINDOW
                and tau > 0.5 * taus[-1 - INNER_WINDOW])

    def destroy(self):
        for obj in (self.system, self.Ht):
            if obj is not None:
                obj.destroy()
