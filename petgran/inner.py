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

The best iterate seen (smallest residual) is the one returned.  Stopping:
max_q ‖Π_K(λ_q − ξ_q g_q) − λ_q‖ ≤ gatol (``-petgran_inner_tao_gatol``),
at most ``-petgran_inner_tao_max_it`` iterations.
"""
import numpy as np
from petsc4py import PETSc

from . import options

METHODS = ("apgd", "spg", "pg")
STEP_GROWTH = 1.25       # optimistic step increase after an accepted step
STEP_SHRINK = 0.5        # backtracking factor
MAX_BACKTRACKS = 20
BB_CLAMP = 1e6           # BB steps stay within [ξ0/BB_CLAMP, ξ0·BB_CLAMP]
Reason = PETSc.TAO.Reason


class ProjectedGradient:
    """TAO Python context.  Before ``tao.solve()`` the caller sets
    :meth:`prepare` (w, Wλ, shift); λ is the TAO solution vector."""

    def __init__(self, W, law):
        self.W, self.law = W, law
        self.method, self.fold = "apgd", False
        self.step = None           # ξ, kept across solves (warm start)
        self.w = self.Wlam = None
        self.shift = None
        self.history = []          # (iteration, residual) of the last solve

    # -- TAO hooks ---------------------------------------------------------
    def setFromOptions(self, tao):
        prefix = tao.getOptionsPrefix() or ""
        self.method = options.get_choice(prefix, "method", self.method, METHODS,
                                         "projected-gradient variant of the inner SOCQP solver")
        self.fold = options.get_bool(prefix, "fold", self.fold,
                                     "update the De Saxce shift at every inner iteration")

    def setUp(self, tao):
        lam = tao.getSolution()
        names = ("c", "g", "x", "d", "Wd", "y", "Wy", "prev", "Wprev", "best", "Wbest")
        self.work = {name: lam.duplicate() for name in names}

    def view(self, tao, viewer):
        viewer.printfASCII(f"petgran projected gradient: method {self.method}, "
                           f"shift {'updated every iteration' if self.fold else 'frozen'}, "
                           f"step {self.step}\n")
        self.W.view(viewer)

    def prepare(self, w, Wlam, shift):
        """w, the maintained product Wλ, and the frozen shift (an array of
        owned blocks, ignored when folding)."""
        self.w, self.Wlam, self.shift = w, Wlam, shift

    # -- helpers -------------------------------------------------------------
    def _linear_term(self, Wlam, c):
        """c = w + (s; 0), s from γ = Wλ + w when folding."""
        if self.fold:
            c.waxpy(1.0, Wlam, self.w)
            shift = self.law.shift(c)
        else:
            shift = self.shift
        c.array[:] = self.w.array + shift.ravel()

    def _initial_step(self, g):
        Wg = self.work["Wd"]
        self.W.mult(g, Wg)
        curvature = g.dot(Wg)
        return g.dot(g) / curvature if curvature > 0 else 1.0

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
            self._linear_term(Wlam, c)
            g.waxpy(1.0, Wlam, c)
        if residual > best:
            v["best"].copy(lam), v["Wbest"].copy(Wlam)
            self._linear_term(Wlam, c)
        tao.setConvergedReason(reason)

    def _projected_direction(self, base, gradient):
        """x = Π_K(base − ξ gradient), d = x − base, Wd."""
        v = self.work
        v["x"].waxpy(-self.step, gradient, base)
        self.law.project(v["x"])
        v["d"].waxpy(-1.0, base, v["x"])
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
        curvature, wd2 = d.dot(Wd), Wd.dot(Wd)
        if curvature > 0 and wd2 > 0:
            self.step = float(np.clip(curvature / wd2, xi0 / BB_CLAMP, xi0 * BB_CLAMP))

    def _apgd_step(self, lam, Wlam, c, theta):
        v = self.work
        y, Wy, gy = v["y"], v["Wy"], v["g"]
        theta_next = 0.5 * (1.0 + np.sqrt(1.0 + 4.0 * theta ** 2))
        beta = (theta - 1.0) / theta_next
        y.waxpy(-1.0, v["prev"], lam), Wy.waxpy(-1.0, v["Wprev"], Wlam)
        y.aypx(beta, lam), Wy.aypx(beta, Wlam)           # y = λ + β(λ − λ_prev)
        gy.waxpy(1.0, Wy, c)
        for _ in range(MAX_BACKTRACKS):
            d, Wd = self._projected_direction(y, gy)
            if d.dot(Wd) <= d.dot(d) / self.step:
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
