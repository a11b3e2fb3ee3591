"""Cadoux's fixed point (Alg. 1) on the dual problem (36).

Loop: γ = Wλ + w; stop if the stopping residual (f_AC or FB) < tol; s ← G(s)
= μ‖γ_T‖ mixed by :mod:`.anderson` (relaxation ω, Anderson depth m); λ ←
argmin of the SOCQP (37/43) at s (the TAO inner solver of :mod:`.inner`),
warm-started by a secant prediction of λ(s) from the last two pairs (s, λ)
(``-petgran_warm_start secant``; ``previous``: the last λ), with the
adaptive inner tolerance of So-bogus, factor · max(tol, min(r, 1)); the
inner solve also ends as soon as the outer test passes.  By default (where
ADMM applies, μ > 0) the first inner solve is folded: the shift follows γ
at every inner iteration; when it stalls instead of passing the outer
test, the loop starts afresh from the entry λ.

:class:`StoppingTest` (tolerance, budget, monitor, stagnation, residual
kind) is shared with the primal Alg. 3 (:mod:`.interior_point`) through
:class:`Progress`.  A loop that ends above its tolerance raises
:class:`ConvergenceError` saying how far it got, why it stopped and which
setting would help.  The defaults and the measurements behind them are in
bench/README.md.
"""
import time
from dataclasses import dataclass, field

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from .. import options
from ..errors import ConvergenceError, InputError
from ..rheology.law import RESIDUALS
from .anderson import Anderson
from .inner import Reason

PREFIX = "petgran_"
# The default stopping test is one the default solver reaches: FB < 1e-2 where
# FB is defined (Bi = 0 and mu > 0 everywhere; Table 2's test), else AC < 1e-6
DEFAULT_TOLS = {"fischer_burmeister": 1e-2, "alart_curnier": 1e-6}
WARM_STARTS = ("secant", "previous")

TOL = options.declare(PREFIX, "tol", float, 1e-2, "tolerance on the stopping residual (-petgran_residual), "
                      "stress units, max over points", shown_default="1e-2 (FB) or 1e-6 (AC)")
RESIDUAL = options.declare(PREFIX, "residual", str, RESIDUALS[0], "residual of the stopping test (max over "
                           "points)", RESIDUALS, shown_default="fischer_burmeister where defined (Bi = 0, "
                           "mu > 0), else alart_curnier")
MAX_IT = options.declare(PREFIX, "max_it", int, 200, "maximum fixed-point iterations")
MONITOR = options.declare(PREFIX, "monitor", bool, False, "print the fixed-point residual")
STAGNATION = options.declare(PREFIX, "stagnation", int, 30, "stop after this many iterations without a 10% "
                             "gain on the best residual (0: never)")
RELAXATION = options.declare(PREFIX, "relaxation", float, 0.5, "relaxation of the De Saxce shift update, "
                             "in (0, 1]")
ANDERSON_DEPTH = options.declare(PREFIX, "anderson_depth", int, 5, "Anderson acceleration of the shift: "
                                 "iterates mixed (0: relaxation only)")
ANDERSON_REGULARISATION = options.declare(PREFIX, "anderson_regularisation", float, 0.0,
                                          "Tikhonov regularisation of Anderson's least squares, relative "
                                          "to the mean eigenvalue of its normal matrix")
INNER_FACTOR = options.declare(PREFIX, "inner_factor", float, 0.3, "inner tolerance = factor * max(tol, "
                               "min(outer residual, 1))", shown_default="0.2 after a stalled fold, 0.3 for "
                               "the Cadoux loop from the first solve, 0.1 if mu = 0")
WARM_START = options.declare(PREFIX, "warm_start", str, WARM_STARTS[0], "start of each inner solve: secant "
                             "prediction or the last lambda", WARM_STARTS)
INNER_MAX_IT = 2000              # -petgran_inner_tao_max_it's default

# Inner factors by situation (bench/README.md, "inner factor")
CADOUX_INNER_FACTOR = 0.3        # the Cadoux loop from the first solve
FOLDED_INNER_FACTOR = 0.2        # the loop after a stalled fold
BINGHAM_INNER_FACTOR = 0.1       # mu = 0: no fixed point, one SOCQP solve restarted
STALL_WINDOW = 15                # iterations without a 10% gain that count as a stall ...
STALL_INNER_FACTOR = 0.1         # ... after which the factor drops to this
STAGNATION_GAIN = 0.9


class StoppingTest:
    """The outer tolerance, budget, monitor, stagnation window and residual
    kind, read once (-petgran_tol, _max_it, _monitor, _stagnation, _residual);
    ``fb_defined``: whether the Fischer-Burmeister residual exists here."""

    def __init__(self, fb_defined):
        self.kind = options.read(RESIDUAL, default=RESIDUALS[0] if fb_defined else RESIDUALS[1])
        if self.kind == "fischer_burmeister" and not fb_defined:
            raise InputError("the Fischer-Burmeister residual needs Bi = 0 and mu > 0 everywhere; "
                             "use -petgran_residual alart_curnier")
        self.tol = options.read(TOL, default=DEFAULT_TOLS[self.kind])
        self.max_it = options.read(MAX_IT)
        self.monitor = options.read(MONITOR)
        self.window = options.read(STAGNATION)
        if not self.tol > 0 or self.max_it < 0 or self.window < 0:
            raise InputError(f"need -petgran_tol > 0, -petgran_max_it >= 0 and -petgran_stagnation >= 0, got "
                             f"{self.tol:g}, {self.max_it}, {self.window}")

    def describe(self):
        return {"residual": self.kind, "tol": self.tol, "max_it": self.max_it, "stagnation": self.window}


def shift_mixing(comm):
    """The shift update: relaxation ω, Anderson depth m (0: the relaxed update
    alone) and its regularisation ρ."""
    omega = options.read(RELAXATION)
    if not 0.0 < omega <= 1.0:
        raise InputError(f"-petgran_relaxation must be in (0, 1], got {omega}")
    depth = options.read(ANDERSON_DEPTH)
    if depth < 0:
        raise InputError(f"-petgran_anderson_depth must be >= 0, got {depth}")
    rho = options.read(ANDERSON_REGULARISATION)
    if not rho >= 0:
        raise InputError(f"-petgran_anderson_regularisation must be >= 0, got {rho:g}")
    return lambda: Anderson(depth, omega, comm, rho)


class SecantWarmStart:
    """Start of the next inner solve: λ(s) is piecewise linear in the shift,
    so with the last two pairs (s_{k-1}, λ_{k-1}), (s_k, λ_k) and the next
    shift s, λ_start = Π_K(λ_k + β(λ_k − λ_{k-1})), β = ⟨Δs, s − s_k⟩ / ‖Δs‖²
    (the secant along the last step; Δs = s_k − s_{k-1}, sums over ranks)."""

    def __init__(self, law):
        self.law, self.pairs = law, []

    def record(self, shift, lam):
        """The inner solution lam (a Vec) at shift."""
        self.pairs = self.pairs[-1:] + [(shift.ravel().copy(), lam.array.copy())]

    def predict(self, shift, lam):
        """Overwrite lam with the prediction at shift; False (lam kept)
        before two pairs or when the last step left s unchanged."""
        if len(self.pairs) < 2:
            return False
        (s0, l0), (s1, l1) = self.pairs
        ds = s1 - s0
        dot, norm2 = self.law.comm.allreduce(np.array([ds @ (shift.ravel() - s1), ds @ ds]))
        if not norm2 > 0:
            return False
        lam.array[:] = l1 + (dot / norm2) * (l1 - l0)
        self.law.project(lam)
        return True


HISTORY_COLUMNS = ("iteration", "seconds", "residual")
FOLD_HISTORY_COLUMNS = ("seconds", "residual")


def labelled(rows, columns=HISTORY_COLUMNS):
    """History rows as labelled columns: {column: [values]}."""
    return {name: [row[i] for row in rows] for i, name in enumerate(columns)}


@dataclass
class FixedPointStats:
    iterations: int = 0
    inner_iterations: int = 0
    residual: float = float("nan")
    residual_kind: str = RESIDUALS[0]
    history: list = field(default_factory=list)       # rows of HISTORY_COLUMNS
    fold_history: list = field(default_factory=list)  # rows of FOLD_HISTORY_COLUMNS, in the fold
    converged: bool = False


class Progress:
    """One loop's bookkeeping under a :class:`StoppingTest`: history,
    monitor, best residual and stagnation."""

    def __init__(self, name, test):
        self.name, self.test = name, test
        self.stats = FixedPointStats(residual_kind=test.kind)
        self.start = time.perf_counter()
        self.best, self.best_it, self.stagnated = float("inf"), 0, False
        self.spent = False          # stopped by the caller's budget

    def done(self, it, residual):
        """Record iteration it; True when the loop must end (converged,
        out of budget or stagnated)."""
        stats, test = self.stats, self.test
        stats.iterations, stats.residual = it, residual
        stats.history.append((it, time.perf_counter() - self.start, residual))
        if test.monitor:
            PETSc.Sys.Print(f"  {it:3d} petgran {self.name}: {stats.residual_kind} residual {residual:.6e}")
        if residual < test.tol:
            stats.converged = True
            return True
        if residual < STAGNATION_GAIN * self.best:
            self.best, self.best_it = residual, it
        self.stagnated = test.window > 0 and it - self.best_it >= test.window
        return it == test.max_it or self.stagnated

    def restart(self, it):
        """The loop starts afresh at iteration it: so do its windows."""
        self.best, self.best_it = float("inf"), it

    def fail(self, detail, advice):
        """The ConvergenceError of a loop that ended above its tolerance."""
        stats, test = self.stats, self.test
        if self.stagnated:
            advice = (f"stagnated: no 10% gain on the best residual {self.best:.3e} (iteration "
                      f"{self.best_it}) in {test.window} iterations; {advice}")
        return ConvergenceError(
            f"{self.name} did not converge: {stats.residual_kind} residual {stats.residual:.3e} > "
            f"tolerance {test.tol:.1e} (-petgran_tol) after {stats.iterations} iterations{detail}; {advice}",
            residual=stats.residual, iterations=stats.iterations, history=stats.history, spent=self.spent)


class CadouxSolver:
    """Alg. 1 set up once over W, the law and the TAO inner solver (``lam``:
    a stress vector of the layout every solve will use); each :meth:`solve`
    takes a new w (36) and starting λ."""

    def __init__(self, W, law, tao, context, lam):
        self.W, self.law, self.tao, self.context = W, law, tao, context
        self.test = StoppingTest(law.fb_defined)
        self.new_mixing = shift_mixing(law.comm)
        self.bingham = law.comm.allreduce(not law.mu.any(), op=MPI.LAND)
        self.secant = options.read(WARM_START) == "secant"
        context.fold = not self.bingham          # folding by default where there is a shift
        tao.setSolution(lam)
        with options.inserted({"petgran_inner_tao_max_it": str(INNER_MAX_IT)}):
            tao.setFromOptions()
        tao.setUp()
        default_factor = (BINGHAM_INNER_FACTOR if self.bingham else
                          FOLDED_INNER_FACTOR if context.fold else CADOUX_INNER_FACTOR)
        self.inner_factor = options.read(INNER_FACTOR, default=default_factor)
        if not self.inner_factor > 0:
            raise InputError(f"-petgran_inner_factor must be positive, got {self.inner_factor:g}")

    def solve(self, w, lam, budget=None):
        """Solve (36) for λ in place (initial guess on entry).  Returns the
        stats and the final γ (a new Vec).  ``budget``: a callable, True once
        the solve has spent its budget (checked between fixed-point
        iterations): then it stops above the tolerance, λ its last iterate."""
        W, law, tao, context = self.W, self.law, self.tao, self.context
        progress = Progress("fixed point", self.test)
        mixing = self.new_mixing()
        predictor = SecantWarmStart(law) if self.secant else None
        inner_factor = self.inner_factor
        context.start_fold()
        tao.setSolution(lam)

        Wlam, gamma = lam.duplicate(), lam.duplicate()
        cold = lam.norm() == 0
        if not cold:
            W.mult(lam, Wlam)
        else:
            Wlam.set(0.0)
        entry = lam.copy(), Wlam.copy()           # where a Cadoux loop after a stalled fold starts
        stats, kind, tol = progress.stats, self.test.kind, self.test.tol

        def outer_done(lam, Wlam):
            """The stopping test at an inner iterate (γ = Wλ + w, as below),
            recorded while folding: the fold is the whole solve at FB < 1e-2."""
            gamma.waxpy(1.0, Wlam, w)
            residual = law.residual(kind, lam, gamma)
            if folding:
                stats.fold_history.append((time.perf_counter() - progress.start, residual))
            return residual < tol

        # a flag, not context.fold: the closure is kept by the context (prepare), and a
        # cycle through the TAO context is collected after PETSc at exit (a SEGV on failure)
        folding = context.fold

        inner_reason = None
        shift, start = None, 0                    # start: the Cadoux loop's first iteration
        for it in range(self.test.max_it + 1):
            gamma.waxpy(1.0, Wlam, w)
            residual = law.residual(kind, lam, gamma)
            if progress.done(it, residual):
                break
            if budget is not None and budget():
                progress.spent = True
                break
            if it - progress.best_it >= STALL_WINDOW:
                inner_factor = min(inner_factor, STALL_INNER_FACTOR)
            if it == start and cold:
                shift = np.zeros_like(law.shift(gamma))   # s_0 = 0: a true pair (s_0, G(s_0)) next
            else:
                shift = mixing.update(shift, law.shift(gamma))
                if predictor and predictor.predict(shift, lam):
                    W.mult(lam, Wlam)
            context.prepare(w, Wlam, shift, outer_done)
            # folding, the inner solve runs until the outer test passes or it stalls
            tao.setTolerances(gatol=0.0 if context.fold else inner_factor * max(tol, min(residual, 1.0)))
            tao.solve()
            stats.inner_iterations += tao.getIterationNumber()
            inner_reason = tao.getConvergedReason()
            if context.fold:                          # only the first solve folds
                context.end_fold(tao.getIterationNumber(), options.reason_name(Reason, inner_reason))
                folding = False
                if inner_reason != Reason.CONVERGED_USER:
                    # it stalled: the Cadoux loop starts afresh from the entry λ (bench/README.md)
                    entry[0].copy(lam), entry[1].copy(Wlam)
                    shift, start = None, it + 1
                    mixing = self.new_mixing()
                    predictor = SecantWarmStart(law) if predictor else None
                    progress.restart(it + 1)
                continue
            if predictor:
                predictor.record(shift, lam)
        context.prepare(None, None, None)             # the closure is not kept past the solve
        for vec in (Wlam, *entry):
            vec.destroy()
        if not stats.converged:
            gamma.destroy()
            last = options.reason_name(Reason, inner_reason) if inner_reason is not None else "none"
            if progress.spent:
                raise progress.fail(" (its caller's budget spent)", "a larger budget")
            raise progress.fail(f" (last inner solve: {last})",
                                "a slow loop near the tolerance may still get there with -petgran_stagnation 0, "
                                "or stop at a looser -petgran_tol; nearly rigid flows (large mu) converge with "
                                "-petgran_solver primal_dual -petgran_pd_form cadoux"
                                if progress.stagnated else "raise -petgran_max_it or -petgran_inner_tao_max_it, "
                                "loosen -petgran_tol, or try another -petgran_inner_method")
        return stats, gamma
