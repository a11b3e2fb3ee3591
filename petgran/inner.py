"""Inner SOCQP solver (37)/(43): min_{λ ∈ K} ½ λᵀWλ + λᵀc, as a TAO Python type.

c = w + (s; 0) with the shift s frozen by the Cadoux loop, or — folding,
``-petgran_inner_fold`` — updated at every iteration from the current
γ = Wλ + w (the fixed point folded into the inner loop, as So-bogus does).
A folded solve runs until the outer test passes or FOLD_WINDOW iterations
bring no 10 % gain on its best residual (reason DIVERGED_USER); the Cadoux
loop (:mod:`fixed_point`) then starts afresh with the shift frozen and the
method ``-petgran_inner_method``.  The folded solve has its own
method, ``-petgran_inner_fold_method`` (default ``admm``).  Folding is the
default where ADMM applies (below) and μ > 0 somewhere.

Methods of the projected-gradient family (§4.4.3, Alg. 2), one Delassus
product per iteration, the product of the accepted step reused as the next
gradient (W is linear: W(λ + t d) = Wλ + t Wd):

- ``pg``   projected direction d = Π(λ − ξg) − λ, exact line search along d;
- ``apgd`` Nesterov/FISTA momentum, backtracking on the quadratic upper
  bound, gradient-based adaptive restart;
- ``spg``  Barzilai–Borwein (BB2) step, no line search;
- ``admm`` the alternating direction method of multipliers on λ = ζ,
  ζ ∈ K, in the metric Ξ⁻¹ (Ξ = diag(ξ_q)), over-relaxed (Boyd et al.
  2011, §3.2 and §3.4.3), penalty σ (``-petgran_inner_admm_penalty``) and
  relaxation α (``-petgran_inner_admm_relaxation``):
      λ⁺ = (W + σΞ⁻¹)⁻¹(σΞ⁻¹(ζ − y) − c),   λ̂ = αλ⁺ + (1 − α)ζ,
      ζ⁺ = Π_K(λ̂ + y),   y⁺ = y + λ̂ − ζ⁺.
  When A = HᵀΞH on the free velocities (P2-P1d or P3-P2d, bulk 1, no
  inertia: the strain rates of the velocity space are stresses, and the
  viscous form is Σ_q ξ_q‖γ_q‖²), ΞW is a projection (WΞW = W) and the
  λ-step is one product: (W + σΞ⁻¹)⁻¹ = (Ξ − ΞWΞ/(1 + σ))/σ.  Checked at
  set-up on one vector (two products).  From y = −Ξg/σ the first λ-step
  needs no product (Wt = (1 + σ)Wζ, and λ⁺ = ζ).  Folding, the state
  (ζ + y, Wλ⁺) is Anderson-mixed (``-petgran_inner_admm_anderson``, memory
  5; 0: none; :class:`anderson.ADMMAnderson`); in the Cadoux loop the
  mixing cost more (silo FB < 1e-2, Meshes 3 / 4: 531 products / no
  convergence against 357 / 2058).  Silo, FB < 1e-2, folded ADMM: 32 / 38
  / 34 / 37 products on Meshes 1–4 (44 / 41 / 42 / 52 with neither of the
  two), where the Cadoux loop with APGD takes 169 / 220 / 494 / 236
  (README).  Its folded fixed point wanders below about 5e-3, hence the
  hand-over to the Cadoux loop at a stall.  The residual and the
  outer test (at every iteration, unless ``-petgran_inner_outer_check 0``)
  use the free gradient of λ⁺, Wλ⁺ + c; an outer test passed that way is
  confirmed with the product Wζ, and the solve ends with the exact Wζ.

Steps are taken in the diagonal metric M = diag(w̄/w_q) (``-petgran_inner_metric
weights``, the default, or ``identity``): the cone is invariant under a
positive scaling of each point, so the projection stays exact, and the
step becomes uniform in strain rate on graded meshes (γ_q scales with w_q).

The best iterate seen (smallest residual) is the one returned.  Stopping:
max_q ‖Π_K(λ_q − ξ_q g_q) − λ_q‖ ≤ gatol (``-petgran_inner_tao_gatol``),
at most ``-petgran_inner_tao_max_it`` iterations, or — every
``-petgran_inner_outer_check`` iterations (default 5, 0: never; ADMM: every
iteration unless 0) — the outer
loop's own stopping test passing at the current λ (reason CONVERGED_USER,
that λ returned): the last inner solve of a Cadoux loop then ends as soon
as the whole problem is solved (silo, FB < 1e-2, inner factor 0.1, Table 2:
Delassus products 417 → 327 on Mesh 2, 671 → 633 on Mesh 3, 565 → 544 on
Mesh 4).
"""
import numpy as np
from petsc4py import PETSc

from . import kernels, options
from .anderson import ADMMAnderson
from .errors import InputError

METHODS = ("apgd", "spg", "pg", "admm")
METRICS = ("weights", "identity")
STEP_GROWTH = 1.25       # optimistic step increase after an accepted step
STEP_SHRINK = 0.5        # backtracking factor
MAX_BACKTRACKS = 20
BB_CLAMP = 1e6           # BB steps stay within [ξ0/BB_CLAMP, ξ0·BB_CLAMP]
OUTER_CHECK = 5          # inner iterations between two evaluations of the outer test
ADMM_PENALTY = 0.3
ADMM_RELAXATION = 1.6
ADMM_ANDERSON = 5            # folded admm: Anderson memory (0: plain ADMM)
PROJECTION_DEFECT = 1e-6     # admm: largest ‖WΞWx − Wx‖ / ‖Wx‖ accepted
FOLD_WINDOW, FOLD_GAIN = 30, 0.9
Reason = PETSc.TAO.Reason


class ProjectedGradient:
    """TAO Python context.  Before ``tao.solve()`` the caller sets
    :meth:`prepare` (w, Wλ, shift); λ is the TAO solution vector.  The
    caller may set ``fold`` (the default of -petgran_inner_fold) before
    ``setFromOptions``, and calls :meth:`end_fold` after the folded solve."""

    def __init__(self, W, law):
        self.W, self.law = W, law
        self.method, self.fold, self.metric_kind = "apgd", False, "weights"
        self.fold_method, self.fold_iterations, self.fold_reason = "admm", None, None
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
                                         "inner SOCQP solver of the Cadoux loop")
        self.fold = options.get_bool(prefix, "fold", self.fold, "first inner solve: the De Saxce shift "
                                     "updated at every iteration until the outer test passes or it stalls")
        self.fold_method = options.get_choice(prefix, "fold_method", self.fold_method, METHODS,
                                              "method of the folded inner solve")
        opts = PETSc.Options()
        self.fold_chosen = any(opts.hasName(prefix + name) for name in ("fold", "fold_method"))
        self.metric_kind = options.get_choice(prefix, "metric", self.metric_kind, METRICS,
                                              "diagonal metric of the projected steps")
        self.outer_check = options.get_int(prefix, "outer_check", self.outer_check,
                                           "inner iterations between evaluations of the outer "
                                           "stopping test (0: never)")
        if self.outer_check < 0:
            raise InputError(f"-{prefix}outer_check must be >= 0, got {self.outer_check}")
        if "admm" in self._methods():
            self.penalty = options.get_real(prefix, "admm_penalty", ADMM_PENALTY,
                                            "ADMM penalty sigma, in the metric of the xi_q")
            self.alpha = options.get_real(prefix, "admm_relaxation", ADMM_RELAXATION,
                                          "ADMM over-relaxation alpha, in (0, 2)")
            self.anderson = options.get_int(prefix, "admm_anderson", ADMM_ANDERSON,
                                            "folded ADMM: Anderson memory on the state "
                                            "(zeta + y, W lambda+) (0: none)")
            if self.anderson < 0:
                raise InputError(f"-{prefix}admm_anderson must be >= 0, got {self.anderson}")
            if not (self.penalty > 0 and 0 < self.alpha < 2):
                raise InputError(f"need -{prefix}admm_penalty > 0 and -{prefix}admm_relaxation in (0, 2), "
                                 f"got {self.penalty:g} and {self.alpha:g}")

    def setUp(self, tao):
        lam = tao.getSolution()
        names = ("c", "g", "Mg", "x", "d", "Wd", "y", "Wy", "prev", "Wprev", "best", "Wbest",
                 "metric", "metric_inv", "tmp")
        self.work = {name: lam.duplicate() for name in names}
        self.work_shift = np.empty((self.law.n, lam.getBlockSize()))
        if self.metric_kind == "weights":
            scale = self.law.weight_metric()
        else:
            scale = np.ones(self.law.n)
        size = lam.getBlockSize()
        self.work["metric"].array[:] = np.repeat(scale, size)
        self.work["metric_inv"].array[:] = np.repeat(1.0 / scale, size)
        if "admm" in self._methods():
            self.work["xi"] = lam.duplicate()
            self.work["xi"].array[:] = np.repeat(self.law.xi, size)
            defect = self._projection_defect()
            if not defect <= PROJECTION_DEFECT:
                if self.method == "admm" or self.fold_chosen:
                    raise InputError(f"ADMM (-petgran_inner_method or _fold_method admm) needs A = H^T Xi H "
                                     f"(P2-P1d or P3-P2d, bulk 1, no inertia): |W Xi W x - W x| / |W x| = "
                                     f"{defect:.1e}; use apgd")
                self.fold = False            # the default fold: only where ADMM applies

    def _methods(self):
        """The methods this solve may use."""
        return (self.method, self.fold_method) if self.fold else (self.method,)

    @property
    def active(self):
        """The method of the next inner solve."""
        return self.fold_method if self.fold else self.method

    def end_fold(self, iterations, reason):
        """After the folded solve (``iterations`` long, ended by ``reason``,
        a TAO reason name): the shift frozen, -petgran_inner_method."""
        self.fold, self.fold_iterations, self.fold_reason, self.step = False, iterations, reason, None

    def _projection_defect(self):
        """‖WΞWx − Wx‖ / ‖Wx‖ for one random x: 0 up to rounding when ADMM's
        one-product λ-step is exact (WΞW = W)."""
        x, Wx, t, Wt = (self.work[name] for name in ("x", "Wd", "y", "Wy"))
        x.setRandom()
        self.W.mult(x, Wx)
        t.pointwiseMult(self.work["xi"], Wx)
        self.W.mult(t, Wt)
        Wt.axpy(-1.0, Wx)
        return Wt.norm() / Wx.norm()

    def view(self, tao, viewer):
        folding = f"first solve folded by {self.fold_method}" if self.fold else "shift frozen"
        viewer.printfASCII(f"petgran inner SOCQP solver: method {self.method}, {folding}, "
                           f"step {self.step}\n")
        self.W.view(viewer)

    def prepare(self, w, Wlam, shift, outer_done=None):
        """w, the maintained product Wλ, the shift (an array of owned
        blocks: frozen, or the first one when folding), and the outer
        stopping test outer_done(λ, Wλ) → bool (or None)."""
        self.w, self.Wlam, self.shift = w, Wlam, shift
        self.outer_done = outer_done

    # -- helpers -------------------------------------------------------------
    def _linear_term(self, Wlam, c):
        """c = w + (s; 0); folding, s = μ‖γ_T‖ with γ = Wλ + w first
        (unrelaxed: silo FB < 1e-2, folded ADMM, the relaxation 0.5 of the
        Cadoux loop took 43 / 81 products on Meshes 2 / 3 against 41 / 42)."""
        if self.fold:
            c.waxpy(1.0, Wlam, self.w)
            self.shift = self.law.shift(c, out=self.work_shift)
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

    def _end(self, it, residual, max_it):
        """Why the solve ends at iteration it, whatever the method (a NaN, a
        stalled fold, the budget), or None."""
        if not np.isfinite(residual):
            return Reason.DIVERGED_NAN
        if self._fold_stalled(it, residual):
            return Reason.DIVERGED_USER
        return Reason.DIVERGED_MAXITS if it == max_it else None

    def _fold_stalled(self, it, residual):
        """Folding: FOLD_WINDOW iterations without a 10 % gain on the best
        residual end the solve (reason DIVERGED_USER)."""
        if not self.fold:
            return False
        best, best_it = self.fold_best
        if residual < FOLD_GAIN * best:
            self.fold_best = residual, it
        return it - self.fold_best[1] >= FOLD_WINDOW

    def _objective(self, lam, Wlam, c):
        return 0.5 * lam.dot(Wlam) + lam.dot(c)

    # -- the solve -------------------------------------------------------
    def solve(self, tao):
        if self.active == "admm":
            self._admm_solve(tao)
            return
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
        self.history, self.fold_best = [], (np.inf, 0)
        reason = None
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
            reason = self._end(it, residual, max_it)
            if reason is not None:
                break
            if self.active == "pg":
                self._pg_step(lam, Wlam, g)
            elif self.active == "apgd":
                theta = self._apgd_step(lam, Wlam, c, theta)
            else:
                self._spg_step(lam, Wlam, xi0)
            if self.fold:                     # c only changes with the shift
                self._linear_term(Wlam, c)
            g.waxpy(1.0, Wlam, c)
        if residual > best and reason not in (Reason.CONVERGED_USER, Reason.DIVERGED_USER):
            v["best"].copy(lam), v["Wbest"].copy(Wlam)
        tao.setConvergedReason(reason)

    def _admm_solve(self, tao):
        """ADMM (module docstring) from ζ = λ, y = −Ξg/σ (the multiplier that
        makes λ a fixed point when it solves the SOCQP)."""
        zeta, Wzeta, v = tao.getSolution(), self.Wlam, self.work
        gatol, max_it = tao.getTolerances()[0], tao.getMaximumIterations()
        sigma, alpha = self.penalty, self.alpha
        c, g, y, t, Wt, Wlp = (v[name] for name in ("c", "g", "y", "x", "Wd", "Wy"))
        xi, lp = v["xi"].array, v["d"].array
        self._linear_term(Wzeta, c)
        g.waxpy(1.0, Wzeta, c)
        y.pointwiseMult(v["xi"], g)
        y.scale(-1.0 / sigma)
        self.history, self.fold_best = [], (np.inf, 0)
        reason, exact = None, True
        mixing = None
        if self.anderson and self.fold:   # in the Cadoux loop it cost more (README)
            mixing = ADMMAnderson(self.anderson, xi, zeta.array + y.array, Wzeta.array, self.law.comm)
        for it in range(max_it + 1):
            residual = self.law.inner_residual(zeta, g)
            self.history.append((it, residual))
            tao.setIterationNumber(it)
            tao.monitor(its=it, f=self._objective(zeta, Wzeta if exact else Wlp, c), res=residual,
                        step=sigma)
            if residual <= gatol:
                reason = Reason.CONVERGED_GATOL
                break
            if self.outer_done and self.outer_check and it > 0 and self.outer_done(zeta, Wlp):
                self.W.mult(zeta, Wzeta)
                exact = True
                if self.outer_done(zeta, Wzeta):
                    reason = Reason.CONVERGED_USER
                    break
            reason = self._end(it, residual, max_it)
            if reason is not None:
                break
            # λ⁺ = (t − ΞWt/(1 + σ))/σ with t = Ξr = σ(ζ − y) − Ξc, and Wλ⁺ = Wt/(1 + σ)
            t.array[:] = sigma * (zeta.array - y.array) - xi * c.array
            if it == 0:                 # t = σζ + ΞWζ from the start's y, so Wt = (1 + σ)Wζ (WΞW = W)
                Wt.array[:] = (1.0 + sigma) * Wzeta.array
            else:
                self.W.mult(t, Wt)
            lp[:] = (t.array - xi * Wt.array / (1.0 + sigma)) / sigma
            Wlp.array[:] = Wt.array / (1.0 + sigma)
            exact = False
            lp *= alpha                                   # λ̂ = αλ⁺ + (1 − α)ζ
            lp += (1.0 - alpha) * zeta.array
            if mixing is None:
                zeta.array[:] = lp + y.array
                self.law.project(zeta)
                y.array[:] += lp - zeta.array
            else:                                         # u⁺ = λ̂ + y, mixed; ζ = Π_K(u), y = u − ζ
                u = mixing.update(lp + y.array, Wlp.array)
                zeta.array[:] = u
                self.law.project(zeta)
                y.array[:] = u - zeta.array
            if self.fold:
                self._linear_term(Wlp, c)
            g.waxpy(1.0, Wlp, c)
        if not exact:
            self.W.mult(zeta, Wzeta)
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
