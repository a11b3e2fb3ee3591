"""The projected-gradient family (§4.4.3, Alg. 2) on the SOCQP (37)/(43).

One Delassus product per iteration, the product of the accepted step reused
as the next gradient (W is linear: W(λ + t d) = Wλ + t Wd):

- ``pg``   projected direction d = Π(λ − ξg) − λ, exact line search along d;
- ``apgd`` Nesterov/FISTA momentum, backtracking on the quadratic upper
  bound, gradient-based adaptive restart (O'Donoghue & Candès);
- ``spg``  Barzilai–Borwein (BB2) step, no line search.

Steps are taken in the diagonal metric M of the context (:mod:`.context`).
The best iterate seen (smallest residual) is the one returned.
"""
import numpy as np

from ...rheology import kernels
from .context import Reason

STEP_GROWTH = 1.25       # optimistic step increase after an accepted step
STEP_SHRINK = 0.5        # backtracking factor
MAX_BACKTRACKS = 20
BB_CLAMP = 1e6           # BB steps stay within [ξ0/BB_CLAMP, ξ0·BB_CLAMP]


class ProjectedGradientMethod:
    """The loop shared by the family; a method is its :meth:`step`."""

    def solve(self, ctx, tao):
        lam, Wlam, v = tao.getSolution(), ctx.Wlam, ctx.work
        gatol = tao.getTolerances()[0]
        max_it = tao.getMaximumIterations()
        c, g = v["c"], v["g"]
        ctx.linear_term(Wlam, c)
        g.waxpy(1.0, Wlam, c)
        if ctx.step is None:
            ctx.step = ctx.initial_step(g)
        self.start(ctx)
        lam.copy(v["prev"]), Wlam.copy(v["Wprev"])
        best = np.inf
        ctx.begin()
        reason = None
        for it in range(max_it + 1):
            residual = ctx.law.inner_residual(lam, g)
            ctx.record(tao, it, residual, ctx.objective(lam, Wlam, c), ctx.step)
            if residual < best:
                best = residual
                lam.copy(v["best"]), Wlam.copy(v["Wbest"])
            if residual <= gatol:
                reason = Reason.CONVERGED_GATOL
                break
            if ctx.outer_check and it > 0 and it % ctx.outer_check == 0 and ctx.outer_passes(lam, Wlam):
                reason = Reason.CONVERGED_USER
                break
            reason = ctx.end_reason(it, residual, max_it)
            if reason is not None:
                break
            self.step(ctx, lam, Wlam, c, g)
            if ctx.fold:                      # c only changes with the shift
                ctx.linear_term(Wlam, c)
            g.waxpy(1.0, Wlam, c)
        if residual > best and reason not in (Reason.CONVERGED_USER, Reason.DIVERGED_USER):
            v["best"].copy(lam), v["Wbest"].copy(Wlam)
        tao.setConvergedReason(reason)

    def start(self, ctx):
        """Per-solve state, before the first step."""
        self.xi0 = ctx.step

    def step(self, ctx, lam, Wlam, c, g):
        raise NotImplementedError


class PG(ProjectedGradientMethod):
    def step(self, ctx, lam, Wlam, c, g):
        d, Wd = ctx.projected_direction(lam, g)
        curvature = d.dot(Wd)
        t = min(1.0, -g.dot(d) / curvature) if curvature > 0 else 1.0
        lam.axpy(t, d), Wlam.axpy(t, Wd)
        ctx.step *= STEP_GROWTH if t >= 1.0 else STEP_SHRINK


class SPG(ProjectedGradientMethod):
    def step(self, ctx, lam, Wlam, c, g):
        d, Wd = ctx.projected_direction(lam, g)
        lam.axpy(1.0, d), Wlam.axpy(1.0, Wd)
        curvature, wd2 = d.dot(Wd), ctx.metric_dot("metric", Wd, Wd)
        if curvature > 0 and wd2 > 0:       # BB2 in the metric: ⟨d, Wd⟩ / ⟨Wd, M Wd⟩
            ctx.step = float(np.clip(curvature / wd2, self.xi0 / BB_CLAMP, self.xi0 * BB_CLAMP))


class APGD(ProjectedGradientMethod):
    def start(self, ctx):
        super().start(ctx)
        self.theta = 1.0

    def step(self, ctx, lam, Wlam, c, g):
        v = ctx.work
        y, Wy, gy = v["y"], v["Wy"], v["g"]
        theta_next = 0.5 * (1.0 + np.sqrt(1.0 + 4.0 * self.theta ** 2))
        beta = (self.theta - 1.0) / theta_next
        # y = λ + β(λ − λ_prev), Wy likewise, gy = Wy + c: one pass (kernels)
        kernels.extrapolate(beta, *(u.array for u in (lam, v["prev"], Wlam, v["Wprev"], c, y, Wy, gy)))
        for _ in range(MAX_BACKTRACKS):
            d, Wd = ctx.projected_direction(y, gy)
            if d.dot(Wd) <= ctx.metric_dot("metric_inv", d, d) / ctx.step:
                break
            ctx.step *= STEP_SHRINK
        lam.copy(v["prev"]), Wlam.copy(v["Wprev"])
        v["x"].copy(lam)
        Wlam.waxpy(1.0, Wy, Wd)
        # restart when the momentum points uphill
        v["d"].waxpy(-1.0, v["prev"], lam)
        if gy.dot(v["d"]) > 0:
            self.theta = 1.0
            return
        ctx.step *= STEP_GROWTH
        self.theta = theta_next
