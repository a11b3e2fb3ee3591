"""Cadoux's fixed point (Alg. 1) on the dual problem (36).

Loop: γ = Wλ + w; stop if the residual (f_AC or FB) < tol; s ← G(s) =
μ‖γ_T‖ mixed by :mod:`anderson` (relaxation ω = 0.5 turns the oscillating
iterates of the silo into steady convergence, Anderson depth 5 nearly
halves their number); λ ← argmin of the SOCQP (37/43) at s (TAO inner
solver, warm-started by a secant prediction of λ(s) from the last two
pairs (s, λ) — ``-petgran_warm_start secant``, or ``previous``: the last
λ — with the adaptive inner tolerance of So-bogus, 0.3·max(tol, min(r, 1))
(0.1· for Bingham fluids, μ = 0, and after a stall);
the inner solve also ends as soon as the outer test passes, see :mod:`inner`).
By default (where ADMM applies, μ > 0) the first inner solve is folded:
the shift follows γ at every inner iteration; when it stalls instead of
passing the outer test, the loop starts afresh from the entry λ.

Options (prefix ``petgran_``): ``-petgran_tol``, ``-petgran_max_it``,
``-petgran_residual``, ``-petgran_monitor``, ``-petgran_stagnation`` (shared
with Alg. 3 through :class:`Progress`), ``-petgran_relaxation`` (ω),
``-petgran_anderson_depth``, ``-petgran_anderson_regularisation``,
``-petgran_inner_factor``,
``-petgran_warm_start``.  A loop that ends
above its tolerance raises :class:`ConvergenceError` saying how far it got
and why it stopped.
"""
import time
from dataclasses import dataclass, field

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from . import options
from .anderson import Anderson
from .errors import ConvergenceError, InputError
from .inner import Reason

PREFIX = "petgran_"
# Silo, FB < 1e-2, seven meshes of 2500-41509 vertices, Delassus products in all:
# factor 0.1: 2827, 0.2: 2633, 0.3: 2088, 0.5: 1447, and 0.7 stalled on three of them.
# At FB < 1e-3 on Mesh 1, 0.3 takes 54 cheaper fixed-point iterations where 0.1 takes
# 24, for about the same products (1657 vs 1897), and 0.5 stalled: 0.3 is the default.
# (These runs predate the stall rule below.)
# Near the tolerance its path is erratic: on Mesh 4 it stalled near FB 1.2e-2
# without the outer check until the stall rule below, and meshes of Mesh 4's
# size (40000/41000/41509/42000 vertices) take 953/1896/236/1770 products at
# 0.3 against 203/199/210/204 at 0.4 and 237/247/226/211 at 0.5.  Both cost
# more at tighter tolerances: five meshes of 2500-3300 vertices, FB < 2e-3,
# 27641 (0.4) and 28070 (0.5) products against 13855; Mesh 1 at FB < 1e-3,
# 3383 (0.4) against 1657 (README, "How robust the default is").
DEFAULT_INNER_FACTOR = 0.3
# With the default fold the factor only acts in the Cadoux loop after a stalled
# fold, that is below the fold's reach (FB about 5e-3), where factors up to 0.25
# avoid the blow-ups of 0.3-0.5 at 2e-3 (single meshes: 1520-3004 products against
# up to 6500 for 0.3 and 14943 for 0.4).
# Silo, Delassus products (stagnation off; bench/robustness.md for 0.1-0.3, the
# others scratch runs of scripts/robustness.py), factor 0.1 / 0.15 /
# 0.2 / 0.25 / 0.3 / 0.4 / 0.5: five meshes of 2500-3300 vertices at FB < 2e-3
# 9687 / 10826 / 9932 / 9779 / 14199 / 27985 / 28414; with three of Mesh 3's size
# at 5e-3 and the five at 5e-3, 18004 / 18780 / 16080 / 20629 / 22623 / 33884 /
# 39151 (at 5e-3 alone no trend: the path is erratic).  Three meshes of Mesh 1's
# size at 1e-3: 6133 (0.1), 5093 (0.2), 5056 (0.3).
FOLDED_INNER_FACTOR = 0.2
# μ = 0 everywhere (Bingham): the shift vanishes, there is no fixed point to
# converge and the factor only spaces the restarts of one SOCQP solve, where
# 0.1 wins: Poiseuille h = 1/32, Bi = 0.3/0.5/0.7/0.9, AC < 1e-6, products
# 256/28/266/151 against 341/47/286/175 (0.3) and 327/25/235/128 (0.03);
# at AC < 1e-12 (Bi = 0.5) 44 s against more than 300 s.
BINGHAM_INNER_FACTOR = 0.1
# A stall (STALL_WINDOW iterations without a 10% gain on the best residual)
# is taken as inexact inner solves keeping the loop above its tolerance: the
# factor drops to 0.1 for the rest of the solve.  Silo, FB < 1e-2: the seven meshes
# above 2036 products in all (Mesh 3 546 -> 494, the others untouched); Mesh 4
# without the outer check converges (2386 products) instead of stalling near
# 1.2e-2; Mesh 1 at FB < 1e-3 with the factor 0.5 converges (1865).  A window
# of 10 costs more (seven meshes 2320: Mesh 3 778).
STALL_WINDOW = 15
STALL_INNER_FACTOR = 0.1
DEFAULT_STAGNATION = 30      # iterations without a 10% gain on the best residual
STAGNATION_GAIN = 0.9
DEFAULT_TOL = 1e-6
DEFAULT_MAX_IT = 200
DEFAULT_INNER_MAX_IT = 2000
DEFAULT_RELAXATION = 0.5
DEFAULT_ANDERSON_DEPTH = 5
RESIDUALS = ("alart_curnier", "fischer_burmeister")
WARM_STARTS = ("secant", "previous")


def stopping_residual():
    """Which residual -petgran_tol applies to (-petgran_residual)."""
    return options.get_choice(PREFIX, "residual", RESIDUALS[0], RESIDUALS,
                              "residual of the stopping test (max over points)")


def relaxation():
    """ω of the relaxed shift update, from -petgran_relaxation."""
    omega = options.get_real(PREFIX, "relaxation", DEFAULT_RELAXATION,
                             "relaxation of the De Saxce shift update, in (0, 1]")
    if not 0.0 < omega <= 1.0:
        raise InputError(f"-petgran_relaxation must be in (0, 1], got {omega}")
    return omega


def shift_mixing(comm):
    """The shift update: relaxation ω (-petgran_relaxation), Anderson
    depth m (-petgran_anderson_depth, 0 for the relaxed update alone) and
    its regularisation ρ (-petgran_anderson_regularisation)."""
    depth = options.get_int(PREFIX, "anderson_depth", DEFAULT_ANDERSON_DEPTH,
                            "Anderson acceleration of the shift: iterates mixed (0: relaxation only)")
    if depth < 0:
        raise InputError(f"-petgran_anderson_depth must be >= 0, got {depth}")
    rho = options.get_real(PREFIX, "anderson_regularisation", 0.0, "Tikhonov regularisation of Anderson's "
                           "least squares, relative to the mean eigenvalue of its normal matrix")
    if not rho >= 0:
        raise InputError(f"-petgran_anderson_regularisation must be >= 0, got {rho:g}")
    return Anderson(depth, relaxation(), comm, rho)


class SecantWarmStart:
    """Start of the next inner solve: λ(s) is piecewise linear in the shift,
    so with the last two pairs (s_{k-1}, λ_{k-1}), (s_k, λ_k) and the next
    shift s, λ_start = Π_K(λ_k + β(λ_k − λ_{k-1})), β = ⟨Δs, s − s_k⟩ / ‖Δs‖²
    (the secant along the last step; Δs = s_k − s_{k-1}, sums over ranks).
    Silo, FB < 1e-2, inner factor 0.1, Delassus products against `previous` (Table 2, same
    run): 259 → 264 (Mesh 1), 296 → 327 (Mesh 2), 1598 → 544 (Mesh 4,
    where `previous` wanders near the tolerance for 26 iterations)."""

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


@dataclass
class FixedPointStats:
    iterations: int = 0
    inner_iterations: int = 0
    residual: float = float("nan")
    residual_kind: str = RESIDUALS[0]
    history: list = field(default_factory=list)   # (outer it, wall time, stopping residual)
    fold_history: list = field(default_factory=list)  # (wall time, stopping residual) in the fold
    converged: bool = False


class Progress:
    """Outer-loop bookkeeping shared by the dual loop and Alg. 3: the
    tolerance, iteration budget, monitor, history and stagnation test
    (options -petgran_tol, _max_it, _monitor, _stagnation, _residual)."""

    def __init__(self, name):
        self.name = name
        self.tol = options.get_real(PREFIX, "tol", DEFAULT_TOL, "tolerance on the stopping residual "
                                    "(-petgran_residual), stress units, max over points")
        self.max_it = options.get_int(PREFIX, "max_it", DEFAULT_MAX_IT, "maximum fixed-point iterations")
        self.monitor = options.get_bool(PREFIX, "monitor", False, "print the fixed-point residual")
        self.window = options.get_int(PREFIX, "stagnation", DEFAULT_STAGNATION, "stop after this many "
                                      "iterations without a 10% gain on the best residual (0: never)")
        if not self.tol > 0 or self.max_it < 0 or self.window < 0:
            raise InputError(f"need -petgran_tol > 0, -petgran_max_it >= 0 and -petgran_stagnation >= 0, got "
                             f"{self.tol:g}, {self.max_it}, {self.window}")
        self.stats = FixedPointStats(residual_kind=stopping_residual())
        self.start = time.perf_counter()
        self.best, self.best_it, self.stagnated = float("inf"), 0, False

    def done(self, it, residual):
        """Record iteration it; True when the loop must end (converged,
        out of budget or stagnated)."""
        stats = self.stats
        stats.iterations, stats.residual = it, residual
        stats.history.append((it, time.perf_counter() - self.start, residual))
        if self.monitor:
            PETSc.Sys.Print(f"  {it:3d} petgran {self.name}: {stats.residual_kind} residual {residual:.6e}")
        if residual < self.tol:
            stats.converged = True
            return True
        if residual < STAGNATION_GAIN * self.best:
            self.best, self.best_it = residual, it
        self.stagnated = self.window > 0 and it - self.best_it >= self.window
        return it == self.max_it or self.stagnated

    def restart(self, it):
        """The loop starts afresh at iteration it: so do its windows."""
        self.best, self.best_it = float("inf"), it

    def fail(self, detail, advice):
        """The ConvergenceError of a loop that ended above its tolerance."""
        stats = self.stats
        if self.stagnated:
            advice = (f"stagnated: no 10% gain on the best residual {self.best:.3e} (iteration "
                      f"{self.best_it}) in {self.window} iterations; {advice}")
        return ConvergenceError(
            f"{self.name} did not converge: {stats.residual_kind} residual {stats.residual:.3e} > "
            f"tolerance {self.tol:.1e} after {stats.iterations} iterations{detail}; {advice}")


def solve_dual(W, w, lam, law, tao, context):
    """Solve (36) for λ in place (initial guess on entry).  Returns the
    stats and the final γ (a new Vec)."""
    progress = Progress("fixed point")
    mixing = shift_mixing(law.comm)
    bingham = law.comm.allreduce(not law.mu.any(), op=MPI.LAND)
    warm_start = options.get_choice(PREFIX, "warm_start", WARM_STARTS[0], WARM_STARTS,
                                    "start of each inner solve: secant prediction or the last lambda")
    predictor = SecantWarmStart(law) if warm_start == "secant" else None
    options.set_default("petgran_inner_tao_max_it", str(DEFAULT_INNER_MAX_IT))
    context.fold = not bingham                # folding by default where there is a shift (inner.py)
    tao.setSolution(lam)
    tao.setFromOptions()
    tao.setUp()
    default_factor = (BINGHAM_INNER_FACTOR if bingham else
                      FOLDED_INNER_FACTOR if context.fold else DEFAULT_INNER_FACTOR)
    inner_factor = options.get_real(PREFIX, "inner_factor", default_factor,
                                    "inner tolerance = factor * max(tol, min(outer residual, 1))")
    if not inner_factor > 0:
        raise InputError(f"-petgran_inner_factor must be positive, got {inner_factor:g}")

    Wlam, gamma = lam.duplicate(), lam.duplicate()
    cold = lam.norm() == 0
    if not cold:
        W.mult(lam, Wlam)
    else:
        Wlam.set(0.0)
    entry = lam.copy(), Wlam.copy()           # where a Cadoux loop after a stalled fold starts
    stats, kind = progress.stats, progress.stats.residual_kind

    def outer_done(lam, Wlam):
        """The stopping test at an inner iterate (γ = Wλ + w, as below),
        recorded while folding: the fold is the whole solve at FB < 1e-2."""
        gamma.waxpy(1.0, Wlam, w)
        residual = law.residual(kind, lam, gamma)
        if folding:
            stats.fold_history.append((time.perf_counter() - progress.start, residual))
        return residual < progress.tol

    # a flag, not context.fold: the closure is kept by the context (prepare), and a
    # cycle through the TAO context is collected after PETSc at exit (a SEGV on failure)
    folding = context.fold

    inner_reason = None
    shift, start = None, 0                    # start: the Cadoux loop's first iteration
    for it in range(progress.max_it + 1):
        gamma.waxpy(1.0, Wlam, w)
        residual = law.residual(kind, lam, gamma)
        if progress.done(it, residual):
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
        tao.setTolerances(gatol=0.0 if context.fold else inner_factor * max(progress.tol, min(residual, 1.0)))
        tao.solve()
        stats.inner_iterations += tao.getIterationNumber()
        inner_reason = tao.getConvergedReason()
        if context.fold:                          # only the first solve folds
            context.end_fold(tao.getIterationNumber(), options.reason_name(Reason, inner_reason))
            folding = False
            if inner_reason != Reason.CONVERGED_USER:
                # It stalled: the Cadoux loop starts afresh.  From the fold's λ and
                # shift it took 1133 / 6394 products (Mesh 2, FB < 5e-3 / 2e-3), from
                # its shift and λ = 0 947 / 4596, from the start 626 / 1645.
                entry[0].copy(lam), entry[1].copy(Wlam)
                shift, start = None, it + 1
                mixing = shift_mixing(law.comm)
                predictor = SecantWarmStart(law) if predictor else None
                progress.restart(it + 1)
            continue
        if predictor:
            predictor.record(shift, lam)
    if not stats.converged:
        last = options.reason_name(Reason, inner_reason) if inner_reason is not None else "none"
        raise progress.fail(f" (last inner solve: {last})",
                            "a slow loop near the tolerance may still get there with -petgran_stagnation 0; "
                            "nearly rigid flows (large mu) converge with -petgran_solver interior_point"
                            if progress.stagnated else "raise -petgran_max_it or -petgran_inner_tao_max_it, "
                            "or try another -petgran_inner_method")
    for vec in (Wlam, *entry):
        vec.destroy()
    return stats, gamma
