"""ADMM on the SOCQP (37): λ = ζ, ζ ∈ K, in the metric Ξ⁻¹ (Ξ = diag(ξ_q)),
over-relaxed (Boyd et al. 2011, §3.2 and §3.4.3), penalty σ and relaxation α:

    λ⁺ = (W + σΞ⁻¹)⁻¹(σΞ⁻¹(ζ − y) − c),   λ̂ = αλ⁺ + (1 − α)ζ,
    ζ⁺ = Π_K(λ̂ + y),   y⁺ = y + λ̂ − ζ⁺.

When A = HᵀΞH on the free velocities (P2-P1d or P3-P2d, bulk 1, no inertia:
the strain rates of the velocity space are stresses, and the viscous form
is Σ_q ξ_q‖γ_q‖²), ΞW is a projection (WΞW = W) and the λ-step is one
product: (W + σΞ⁻¹)⁻¹ = (Ξ − ΞWΞ/(1 + σ))/σ.  The context checks it at
set-up on one vector (two products).  Otherwise (inertia: A = HᵀΞH + M/Δt
in the step's metric) the λ-step is one product with V = H B⁻¹ Hᵀ, B = A +
Hᵀ(Ξ/σ)H factorised once (Woodbury: (W + σΞ⁻¹)⁻¹ = (Ξ − ΞVΞ/σ)/σ).
Either way it is written λ⁺ = (t − ΞWλ⁺)/σ with Wλ⁺ = Wt/(1 + σ) or Vt/σ.
From y = −Ξg/σ the first λ-step needs no product (λ⁺ = ζ).  Folding, the
state (ζ + y, Wλ⁺) is Anderson-mixed (:class:`..anderson.ADMMAnderson`; in the Cadoux loop the
mixing costs more, bench/README.md).  The residual and the outer test use
the free gradient of λ⁺, Wλ⁺ + c; an inner or outer test passed that way is
confirmed with the product Wζ (ζ, not λ⁺, is returned: a Cadoux loop fed
unconfirmed solves stagnated, bench/README.md), and the solve ends
with the exact Wζ.
"""
from ... import options
from ...errors import InputError
from ..anderson import ADMMAnderson
from .context import PREFIX, Reason

# σ and α from a scan on the silo (bench/README.md)
PENALTY = options.declare(PREFIX, "admm_penalty", float, 0.3, "ADMM penalty sigma, in the metric of the xi_q")
RELAXATION = options.declare(PREFIX, "admm_relaxation", float, 1.6, "ADMM over-relaxation alpha, in (0, 2)")
ANDERSON = options.declare(PREFIX, "admm_anderson", int, 5,
                           "folded ADMM: Anderson memory on the state (zeta + y, W lambda+) (0: none)")
PROJECTION_DEFECT = 1e-6     # largest ‖WΞWx − Wx‖ / ‖Wx‖ accepted


class ADMM:
    def set_from_options(self, prefix):
        self.penalty = options.read(PENALTY, prefix=prefix)
        self.alpha = options.read(RELAXATION, prefix=prefix)
        self.anderson = options.read(ANDERSON, prefix=prefix)
        if self.anderson < 0:
            raise InputError(f"-{prefix}admm_anderson must be >= 0, got {self.anderson}")
        if not (self.penalty > 0 and 0 < self.alpha < 2):
            raise InputError(f"need -{prefix}admm_penalty > 0 and -{prefix}admm_relaxation in (0, 2), "
                             f"got {self.penalty:g} and {self.alpha:g}")

    @staticmethod
    def applies(ctx):
        """Whether the one-product λ-step is exact (WΞW = W)."""
        return ctx.projection_defect() <= PROJECTION_DEFECT

    def solve(self, ctx, tao):
        """From ζ = λ, y = −Ξg/σ (the multiplier that makes λ a fixed point
        when it solves the SOCQP)."""
        zeta, Wzeta, v = tao.getSolution(), ctx.Wlam, ctx.work
        gatol, max_it = tao.getTolerances()[0], tao.getMaximumIterations()
        sigma, alpha = self.penalty, self.alpha
        c, g, y, t, Wlp = (v[name] for name in ("c", "g", "y", "x", "Wy"))
        xi, lp = v["xi"].array, v["d"].array
        ctx.linear_term(Wzeta, c)
        g.waxpy(1.0, Wzeta, c)
        y.pointwiseMult(v["xi"], g)
        y.scale(-1.0 / sigma)
        ctx.begin()
        reason, exact = None, True
        mixing = None
        if self.anderson and ctx.fold:
            mixing = ADMMAnderson(self.anderson, xi, zeta.array + y.array, Wzeta.array, ctx.law.comm)
        for it in range(max_it + 1):
            residual = ctx.law.inner_residual(zeta, g)
            if residual <= gatol and not exact:      # g is λ⁺'s gradient: confirmed at ζ
                ctx.W.mult(zeta, Wzeta)
                exact = True
                g.waxpy(1.0, Wzeta, c)
                residual = ctx.law.inner_residual(zeta, g)
            ctx.record(tao, it, residual, ctx.objective(zeta, Wzeta if exact else Wlp, c), sigma)
            if residual <= gatol:
                reason = Reason.CONVERGED_GATOL
                break
            if ctx.outer_check and it > 0 and ctx.outer_passes(zeta, Wlp):
                if not exact:                        # Wζ may be there already, from the inner test
                    ctx.W.mult(zeta, Wzeta)
                    exact = True
                if ctx.outer_passes(zeta, Wzeta):
                    reason = Reason.CONVERGED_USER
                    break
            reason = ctx.end_reason(it, residual, max_it)
            if reason is not None:
                break
            # λ⁺ = (t − ΞWλ⁺)/σ with t = Ξr = σ(ζ − y) − Ξc and Wλ⁺ from one product
            t.array[:] = sigma * (zeta.array - y.array) - xi * c.array
            if it == 0:                 # t = σζ + ΞWζ from the start's y: λ⁺ = ζ, Wλ⁺ = Wζ
                Wlp.array[:] = Wzeta.array
            else:
                ctx.admm_product(t, Wlp, sigma)
            lp[:] = (t.array - xi * Wlp.array) / sigma
            exact = False
            lp *= alpha                                   # λ̂ = αλ⁺ + (1 − α)ζ
            lp += (1.0 - alpha) * zeta.array
            if mixing is None:
                zeta.array[:] = lp + y.array
                ctx.law.project(zeta)
                y.array[:] += lp - zeta.array
            else:                                         # u⁺ = λ̂ + y, mixed; ζ = Π_K(u), y = u − ζ
                u = mixing.update(lp + y.array, Wlp.array)
                zeta.array[:] = u
                ctx.law.project(zeta)
                y.array[:] = u - zeta.array
            if ctx.fold:
                ctx.linear_term(Wlp, c)
            g.waxpy(1.0, Wlp, c)
        if not exact:
            ctx.W.mult(zeta, Wzeta)
        tao.setConvergedReason(reason)
