"""Inner SOCQP solver (37)/(43): min_{λ ∈ K} ½ λᵀWλ + λᵀc, as a TAO Python type.

c = w + (s; 0) with the shift s frozen by the Cadoux loop, or updated at
every iteration from the current γ = Wλ + w when ``-petgran_inner_fold``
is set (the fixed point folded into the inner loop, as So-bogus does).

Methods of the projected-gradient family (§4.4.3, Alg. 2), one Delassus
product per iteration, the product of the accepted step reused as the next
gradient (W is linear: W(λ + t d) = Wλ + t Wd):

- ``pg``   projected direction d = Π(λ − ξg) − λ, exact line search along d;
- ``apgd`` Nesterov/FISTA momentum, backtracking on the quadratic upper
  bound, gradient-based adaptive restart;
- ``spg``  Barzilai–Borwein (BB2) step, no line search.

Steps are taken in the diagonal metric M = diag(w̄/w_q) (``-petgran_inner_metric
weights``, the default, or ``identity``): the cone is invariant under a
positive scaling of each point, so the projection stays exact, and the
step becomes uniform in strain rate on graded meshes (γ_q scales with w_q).

The best iterate seen (smallest residual) is the one returned.  Stopping:
max_q ‖Π_K(λ_q − ξ_q g_q) − λ_q‖ ≤ gatol (``-petgran_inner_tao_gatol``),
at most ``-petgran_inner_tao_max_it`` iterations, or — every
``-petgran_inner_outer_check`` iterations (default 5, 0: never) — the outer
loop's own stopping test passing at the current λ (reason CONVERGED_USER,
that λ returned): the last inner solve of a Cadoux loop then ends as soon
as the whole problem is solved (silo, FB < 1e-2, inner factor 0.1, Table 2:
Delassus products 417 → 327 on Mesh 2, 671 → 633 on Mesh 3, 565 → 544 on
Mesh 4).
"""
import numpy as np
from petsc4py import PETSc

from . import kernels, options
from .errors import InputError

METHODS = ("apgd", "spg", "pg")
METRICS = ("weights", "identity")
STEP_GROWTH = 1.25       # optimistic step increase after an accepted step
STEP_SHRINK = 0.5        # backtracking factor
MAX_BACKTRACKS = 20
BB_CLAMP = 1e6           # BB steps stay within [ξ0/BB_CLAMP, ξ0·BB_CLAMP]
OUTER_CHECK = 5          # inner iterations between two evaluations of the outer test
Reason = PETSc.TAO.Reason


class ProjectedGradient:
    """TAO Python context.  Before ``tao.solve()`` the caller sets
    :meth:`prepare` (w, Wλ, shift); λ is the TAO solution vector."""

    def __init__(self, W, law):
        self.W, self.law = W, law
        self.method, self.fold, self.metric_kind = "apgd", False, "weights"
        self.outer_check = OUTER_CHECK
        self.step = None           # ξ, kept across solves (warm start)
        self.w = self.Wlam = None
        self.shift = None
        self.outer_done = None
        self.history = []          # (iteration, residual) of the last solve

    # -- TAO hooks ---------------------------------------------------------
    def setFromOptions(self, tao):
        prefix = tao.getOptionsPrefix() or ""
        self.method = options.get_choice(prefix, "method", self.method, METHODS,
                                         "projected-gradient variant of the inner SOCQP solver")
        self.fold = options.get_bool(prefix, "fold", self.fold,
                                     "update the De Saxce shift at every inner iteration")
        self.metric_kind = options.get_choice(prefix, "metric", self.metric_kind, METRICS,
                                              "diagonal metric of the projected steps")
        self.outer_check = options.get_int(prefix, "outer_check", self.outer_check,
                                           "inner iterations between evaluations of the outer "
                                           "stopping test (0: never)")
        if self.outer_check < 0:
            raise InputError(f"-{prefix}outer_check must be >= 0, got {self.outer_check}")

    def setUp(self, tao):
        lam = tao.getSolution()
        names = ("c", "g", "Mg", "x", "d", "Wd", "y", "Wy", "prev", "Wprev", "best", "Wbest",
                 "metric", "metric_inv", "tmp")
        self.work = {name: lam.duplicate() for name in names}
        if self.metric_kind == "weights":
            scale = self.law.weight_metric()
        else:
            scale = np.ones(self.law.n)
        size = lam.getBlockSize()
        self.work["metric"].array[:] = np.repeat(scale, size)
        self.work["metric_inv"].array[:] = np.repeat(1.0 / scale, size)

    def view(self, tao, viewer):
        viewer.printfASCII(f"petgran projected gradient: method {self.method}, "
                           f"shift {'updated every iteration' if self.fold else 'frozen'}, "
                           f"step {self.step}\n")
        self.W.view(viewer)

    def prepare(self, w, Wlam, shift, relaxation, outer_done=None):
        """w, the maintained product Wλ, the shift (an array of owned
        blocks: frozen, or the start of the relaxed updates when folding),
        and the outer stopping test outer_done(λ, Wλ) → bool (or None)."""
        self.w, self.Wlam, self.shift, self.relaxation = w, Wlam, shift, relaxation
        self.outer_done = outer_done

    # -- helpers -------------------------------------------------------------
    def _linear_term(self, Wlam, c):
        """c = w + (s; 0); when folding s ← (1 − ω)s + ω μ‖γ_T‖ with γ = Wλ + w."""
        if self.fold:
            c.waxpy(1.0, Wlam, self.w)
            self.shift = (1.0 - self.relaxation) * self.shift + self.relaxation * self.law.shift(c)
        c.array[:] = self.w.array + self.shift.ravel()

    def _metric_dot(self, which, x, y):
        """⟨x, M y⟩ (which = "metric") or ⟨x, M⁻¹ y⟩ (which = "metric_inv")."""
        tmp = self.work["tmp"]
        tmp.pointwiseMult(self.work[which], y)
        return x.dot(tmp)

    def _initial_step(self, g):
        """Exact minimiser of J along −Mg."""
        Mg, WMg = self.work["Mg"], self.work["Wd"]
        Mg.pointwiseMult(self.work["metric"], g)
        self.W.mult(Mg, WMg)
        curvature = Mg.dot(WMg)
        return g.dot(Mg) / curvature if curvature > 0 else 1.0

    def _objective(self, lam, Wlam, c):
        return 0.5 * lam.dot(Wlam) + lam.dot(c)

    # -- the solve -------------------------------------------------------
    def solve(self, tao):
        lam, Wlam, v = tao.getSolution(), self.Wlam, self.work
        gatol = tao.getTolerances()[0]
        max_it = tao.getMaximumIterations()
        c, g = v["c"], v["g"]
        self._linear_term(Wlam, c)
        g.waxpy(1.0, Wlam, c)
        if self.step is None:
            self.step = self._initial_step(g)
        xi0 = self.step
        theta = 1.0
        lam.copy(v["prev"]), Wlam.copy(v["Wprev"])
        best = np.inf
        self.history = []
        reason = Reason.DIVERGED_MAXITS
        for it in range(max_it + 1):
            residual = self.law.inner_residual(lam, g)
            self.history.append((it, residual))
            tao.setIterationNumber(it)
            tao.monitor(its=it, f=self._objective(lam, Wlam, c), res=residual, step=self.step)
            if residual < best:
                best = residual
                lam.copy(v["best"]), Wlam.copy(v["Wbest"])
            if residual <= gatol:
                reason = Reason.CONVERGED_GATOL
                break
            if (self.outer_done and self.outer_check and it > 0 and it % self.outer_check == 0
                    and self.outer_done(lam, Wlam)):
                reason = Reason.CONVERGED_USER
                break
            if not np.isfinite(residual):
                reason = Reason.DIVERGED_NAN
                break
            if it == max_it:
                break
            if self.method == "pg":
                self._pg_step(lam, Wlam, g)
            elif self.method == "apgd":
                theta = self._apgd_step(lam, Wlam, c, theta)
            else:
                self._spg_step(lam, Wlam, xi0)
            if self.fold:                     # c only changes with the shift
                self._linear_term(Wlam, c)
            g.waxpy(1.0, Wlam, c)
        if residual > best and reason != Reason.CONVERGED_USER:
            v["best"].copy(lam), v["Wbest"].copy(Wlam)
            if self.fold:
                self._linear_term(Wlam, c)
        tao.setConvergedReason(reason)

    def _projected_direction(self, base, gradient):
        """x = Π_K(base − ξ M gradient), d = x − base, Wd."""
        v = self.work
        self.law.projected_step(self.step, base, gradient, v["metric"], v["x"], v["d"])
        self.W.mult(v["d"], v["Wd"])
        return v["d"], v["Wd"]

    def _pg_step(self, lam, Wlam, g):
        d, Wd = self._projected_direction(lam, g)
        curvature = d.dot(Wd)
        t = min(1.0, -g.dot(d) / curvature) if curvature > 0 else 1.0
        lam.axpy(t, d), Wlam.axpy(t, Wd)
        self.step *= STEP_GROWTH if t >= 1.0 else STEP_SHRINK

    def _spg_step(self, lam, Wlam, xi0):
        g = self.work["g"]
        d, Wd = self._projected_direction(lam, g)
        lam.axpy(1.0, d), Wlam.axpy(1.0, Wd)
        curvature, wd2 = d.dot(Wd), self._metric_dot("metric", Wd, Wd)
        if curvature > 0 and wd2 > 0:       # BB2 in the metric: ⟨d, Wd⟩ / ⟨Wd, M Wd⟩
            self.step = float(np.clip(curvature / wd2, xi0 / BB_CLAMP, xi0 * BB_CLAMP))

    def _apgd_step(self, lam, Wlam, c, theta):
        v = self.work
        y, Wy, gy = v["y"], v["Wy"], v["g"]
        theta_next = 0.5 * (1.0 + np.sqrt(1.0 + 4.0 * theta ** 2))
        beta = (theta - 1.0) / theta_next
        # y = λ + β(λ − λ_prev), Wy likewise, gy = Wy + c: one pass (kernels)
        kernels.extrapolate(beta, *(u.array for u in (lam, v["prev"], Wlam, v["Wprev"], c, y, Wy, gy)))
        for _ in range(MAX_BACKTRACKS):
            d, Wd = self._projected_direction(y, gy)
            if d.dot(Wd) <= self._metric_dot("metric_inv", d, d) / self.step:
                break
            self.step *= STEP_SHRINK
        lam.copy(v["prev"]), Wlam.copy(v["Wprev"])
        v["x"].copy(lam)
        Wlam.waxpy(1.0, Wy, Wd)
        # restart when the momentum points uphill (O'Donoghue & Candès)
        v["d"].waxpy(-1.0, v["prev"], lam)
        if gy.dot(v["d"]) > 0:
            return 1.0
        self.step *= STEP_GROWTH
        return theta_next


def inner_solver(W, law, comm):
    """TAO object of Python type with prefix ``petgran_inner_``."""
    context = ProjectedGradient(W, law)
    tao = PETSc.TAO().createPython(context, comm=comm)
    tao.setOptionsPrefix("petgran_inner_")
    return tao, context
