"""The inner SOCQP solver (37)/(43) as one TAO Python type: min_{λ ∈ K} ½ λᵀWλ + λᵀc.

c = w + (s; 0) with the shift s frozen by the Cadoux loop, or — folding,
``-petgran_inner_fold`` — updated at every iteration from the current
γ = Wλ + w (the fixed point folded into the inner loop, as So-bogus does).
A folded solve runs until the outer test passes or FOLD_WINDOW iterations
bring no 10 % gain on its best residual (reason DIVERGED_USER); the Cadoux
loop (:mod:`..cadoux`) then starts afresh with the shift frozen and the
method ``-petgran_inner_method``.  The folded solve has its own method,
``-petgran_inner_fold_method`` (default ``admm``).  Folding is the default
where ADMM applies and μ > 0 somewhere.

This context holds what every method shares (work vectors, the metric, the
shift, the stopping tests); each method is a class of its own
(:mod:`.projected_gradient`: pg, apgd, spg; :mod:`.admm`).

Steps are taken in the diagonal metric M = diag(w̄/w_q) (``-petgran_inner_metric
weights``, the default, or ``identity``): the cone is invariant under a
positive scaling of each point, so the projection stays exact, and the
step becomes uniform in strain rate on graded meshes (γ_q scales with w_q).

Stopping: max_q ‖Π_K(λ_q − ξ_q g_q) − λ_q‖ ≤ gatol (``-petgran_inner_tao_gatol``),
at most ``-petgran_inner_tao_max_it`` iterations, or — every
``-petgran_inner_outer_check`` iterations (ADMM: every iteration unless 0)
— the outer loop's own stopping test passing at the current λ (reason
CONVERGED_USER, that λ returned): the last inner solve of a Cadoux loop
then ends as soon as the whole problem is solved.
"""
import numpy as np
from petsc4py import PETSc

from ... import options
from ...errors import InputError

PREFIX = "petgran_inner_"
METHODS = ("apgd", "spg", "pg", "admm")
METRICS = ("weights", "identity")
FOLD_WINDOW, FOLD_GAIN = 30, 0.9
Reason = PETSc.TAO.Reason

METHOD = options.declare(PREFIX, "method", str, "apgd", "inner SOCQP solver of the Cadoux loop", METHODS)
FOLD = options.declare(PREFIX, "fold", bool, True, "first inner solve: the De Saxce shift updated at every "
                       "iteration until the outer test passes or it stalls",
                       shown_default="1 if mu > 0 somewhere and ADMM applies, else 0")
FOLD_METHOD = options.declare(PREFIX, "fold_method", str, "admm", "method of the folded inner solve", METHODS)
METRIC = options.declare(PREFIX, "metric", str, "weights", "diagonal metric of the projected steps", METRICS)
OUTER_CHECK = options.declare(PREFIX, "outer_check", int, 5, "inner iterations between evaluations of the "
                              "outer stopping test (0: never; ADMM: every iteration unless 0)")


def _method(name):
    from .admm import ADMM
    from .projected_gradient import APGD, PG, SPG
    return {"apgd": APGD, "spg": SPG, "pg": PG, "admm": ADMM}[name]()


class InnerSolver:
    """TAO Python context.  Before ``tao.solve()`` the caller sets
    :meth:`prepare` (w, Wλ, shift); λ is the TAO solution vector.  The
    caller may set ``fold`` (the default of -petgran_inner_fold) before
    ``setFromOptions``, and calls :meth:`end_fold` after the folded solve."""

    def __init__(self, W, law, stiffened=None):
        self.W, self.law = W, law
        # stiffened(ξ, σ) → (V, its Delassus context): ADMM's λ-step where WΞW ≠ W
        self.stiffened = stiffened
        self.V = self.V_context = None
        self.fold = False
        self.fold_iterations, self.fold_reason = None, None
        self.step = None           # ξ, kept across solves (warm start)
        self.w = self.Wlam = None
        self.shift = None
        self.outer_done = None
        self.history = []          # (iteration, residual) of the last solve

    # -- TAO hooks ---------------------------------------------------------
    def setFromOptions(self, tao):
        prefix = tao.getOptionsPrefix() or ""
        self.method = options.read(METHOD, prefix=prefix)
        self.fold = options.read(FOLD, default=self.fold, prefix=prefix)
        self.fold_method = options.read(FOLD_METHOD, prefix=prefix)
        opts = PETSc.Options()
        self.fold_chosen = any(opts.hasName(prefix + name) for name in ("fold", "fold_method"))
        self.metric_kind = options.read(METRIC, prefix=prefix)
        self.outer_check = options.read(OUTER_CHECK, prefix=prefix)
        if self.outer_check < 0:
            raise InputError(f"-{prefix}outer_check must be >= 0, got {self.outer_check}")
        self.methods = {name: _method(name) for name in self._names()}
        for method in self.methods.values():
            if hasattr(method, "set_from_options"):
                method.set_from_options(prefix)

    def setUp(self, tao):
        lam = tao.getSolution()
        names = ("c", "g", "Mg", "x", "d", "Wd", "y", "Wy", "prev", "Wprev", "best", "Wbest",
                 "metric", "metric_inv", "tmp")
        self.work = {name: lam.duplicate() for name in names}
        self.work_shift = np.empty((self.law.n, lam.getBlockSize()))
        scale = self.law.weight_metric() if self.metric_kind == "weights" else np.ones(self.law.n)
        size = lam.getBlockSize()
        self.work["metric"].array[:] = np.repeat(scale, size)
        self.work["metric_inv"].array[:] = np.repeat(1.0 / scale, size)
        if "admm" in self.methods:
            self.work["xi"] = lam.duplicate()
            self.work["xi"].array[:] = np.repeat(self.law.xi, size)
            if not self.methods["admm"].applies(self):
                if self.stiffened is not None:       # λ-step through B = A + Hᵀ(Ξ/σ)H
                    self.V, self.V_context = self.stiffened(self.work["xi"], self.methods["admm"].penalty)
                elif self.method == "admm" or self.fold_chosen:
                    raise InputError(f"ADMM (-petgran_inner_method or _fold_method admm) needs A = H^T Xi H "
                                     f"in a creeping flow (P2-P1d or P3-P2d, bulk 1): |W Xi W x - W x| / |W x| "
                                     f"= {self.projection_defect():.1e}; use apgd")
                else:
                    self.fold = False        # the default fold: only where ADMM applies
        self.can_fold = self.fold

    def solve(self, tao):
        self.methods[self.active].solve(self, tao)

    def view(self, tao, viewer):
        folding = f"first solve folded by {self.fold_method}" if self.fold else "shift frozen"
        viewer.printfASCII(f"petgran inner SOCQP solver: method {self.method}, {folding}, "
                           f"step {self.step}\n")
        self.W.view(viewer)

    # -- what the caller sets ----------------------------------------------
    def _names(self):
        """The methods this solver may use."""
        return {self.method, self.fold_method} if self.fold else {self.method}

    @property
    def active(self):
        """The method of the next inner solve."""
        return self.fold_method if self.fold else self.method

    def prepare(self, w, Wlam, shift, outer_done=None):
        """w, the maintained product Wλ, the shift (an array of owned
        blocks: frozen, or the first one when folding), and the outer
        stopping test outer_done(λ, Wλ) → bool (or None)."""
        self.w, self.Wlam, self.shift = w, Wlam, shift
        self.outer_done = outer_done

    def start_fold(self):
        """The next solve (the first of a Cadoux loop) folds, where it can."""
        self.fold, self.fold_iterations, self.fold_reason, self.step = self.can_fold, None, None, None

    def end_fold(self, iterations, reason):
        """After the folded solve (``iterations`` long, ended by ``reason``,
        a TAO reason name): the shift frozen, -petgran_inner_method."""
        self.fold, self.fold_iterations, self.fold_reason, self.step = False, iterations, reason, None

    # -- shared by the methods ---------------------------------------------
    def begin(self):
        """A solve starts: its history and the fold's stall window."""
        self.history, self.fold_best = [], (np.inf, 0)

    def record(self, tao, it, residual, objective, step):
        self.history.append((it, residual))
        tao.setIterationNumber(it)
        tao.monitor(its=it, f=objective, res=residual, step=step)

    def outer_passes(self, lam, Wlam):
        """The outer loop's stopping test at (λ, Wλ), where the caller gave one."""
        return self.outer_done is not None and self.outer_done(lam, Wlam)

    def admm_product(self, t, out, sigma):
        """Wλ⁺ of ADMM's λ-step λ⁺ = (t − ΞWλ⁺)/σ, from t = Ξr: Wt/(1 + σ)
        where WΞW = W (one W product), else Vt/σ (:func:`..linalg.delassus.
        stiffened_delassus`)."""
        if self.V is None:
            self.W.mult(t, out)
            out.scale(1.0 / (1.0 + sigma))
        else:
            self.V.mult(t, out)
            out.scale(1.0 / sigma)

    def projection_defect(self):
        """‖WΞWx − Wx‖ / ‖Wx‖ for one random x: 0 up to rounding when ADMM's
        one-product λ-step is exact (WΞW = W)."""
        x, Wx, t, Wt = (self.work[name] for name in ("x", "Wd", "y", "Wy"))
        x.setRandom()
        self.W.mult(x, Wx)
        t.pointwiseMult(self.work["xi"], Wx)
        self.W.mult(t, Wt)
        Wt.axpy(-1.0, Wx)
        return Wt.norm() / Wx.norm()

    def linear_term(self, Wlam, c):
        """c = w + (s; 0); folding, s = μ‖γ_T‖ with γ = Wλ + w first
        (unrelaxed, bench/README.md)."""
        if self.fold:
            c.waxpy(1.0, Wlam, self.w)
            self.shift = self.law.shift(c, out=self.work_shift)
        c.array[:] = self.w.array + self.shift.ravel()

    def metric_dot(self, which, x, y):
        """⟨x, M y⟩ (which = "metric") or ⟨x, M⁻¹ y⟩ (which = "metric_inv")."""
        tmp = self.work["tmp"]
        tmp.pointwiseMult(self.work[which], y)
        return x.dot(tmp)

    def initial_step(self, g):
        """Exact minimiser of J along −Mg."""
        Mg, WMg = self.work["Mg"], self.work["Wd"]
        Mg.pointwiseMult(self.work["metric"], g)
        self.W.mult(Mg, WMg)
        curvature = Mg.dot(WMg)
        return g.dot(Mg) / curvature if curvature > 0 else 1.0

    def projected_direction(self, base, gradient):
        """x = Π_K(base − ξ M gradient), d = x − base, Wd."""
        v = self.work
        self.law.projected_step(self.step, base, gradient, v["metric"], v["x"], v["d"])
        self.W.mult(v["d"], v["Wd"])
        return v["d"], v["Wd"]

    def end_reason(self, it, residual, max_it):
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

    def objective(self, lam, Wlam, c):
        return 0.5 * lam.dot(Wlam) + lam.dot(c)


def inner_solver(W, law, comm, fold, stiffened=None):
    """TAO object of Python type with prefix ``petgran_inner_``; ``fold`` is the
    default of -petgran_inner_fold; ``stiffened``: see :class:`InnerSolver`."""
    context = InnerSolver(W, law, stiffened)
    context.fold = fold
    tao = PETSc.TAO().createPython(context, comm=comm)
    tao.setOptionsPrefix(PREFIX)
    return tao, context
