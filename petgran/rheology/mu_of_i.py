"""The μ(I) rheology (§6.2.2; Jop, Forterre & Pouliquen 2006), evaluated explicitly.

μ(I) = μ_s + Δμ / (I₀/I + 1), with the inertial number I = |D(u)| d_p / √(p/ρ).
In the paper's dimensionless units (lengths L, velocities √(gL), stresses
ρgL) this reads I = |D| d / √p with d = d_p/L (the paper takes L = 11.2 d_p).
|D| is the shear rate, the norm of the deviatoric strain rate in the paper's
norm |τ| = √(τ:τ/2): at a constraint point |D| = ‖γ_T‖ / (2 w_q), since
γ_q = 2 w_q χ⁻¹(D(u)(x_q)) and χ is orthonormal for that norm.  The pressure
is p = λ_N √(2/d) (eq. 12a).

Evaluated per constraint point from the previous step's γ and λ (explicit, as
in the paper and sand6); μ only changes the law, never A.  The limits are
taken without dividing by zero: a rigid point (|D| = 0) has I = 0, μ = μ_s; a
flowing point without pressure (p = 0 < |D|) has I = ∞, μ = μ_s + Δμ.
"""
from dataclasses import dataclass

import numpy as np

from ..errors import InputError


@dataclass(frozen=True)
class MuOfI:
    mu_s: float          # static friction coefficient
    delta_mu: float      # μ_2 − μ_s
    i0: float            # I₀
    grain: float         # d_p / L

    def __post_init__(self):
        if not (self.mu_s > 0 and self.delta_mu >= 0 and self.i0 > 0 and self.grain > 0):
            raise InputError(f"mu(I) needs mu_s > 0, delta_mu >= 0, i0 > 0 and grain > 0, got mu_s = {self.mu_s}, "
                             f"delta_mu = {self.delta_mu}, i0 = {self.i0}, grain = {self.grain}")

    def inertial_number(self, shear_rate, pressure):
        """I = |D| d / √p per point, ∞ where p ≤ 0 < |D| and 0 where |D| = 0."""
        shear_rate = np.asarray(shear_rate, dtype=float)
        root = np.sqrt(np.maximum(pressure, 0.0))
        flowing = shear_rate > 0
        out = np.zeros_like(shear_rate)
        out[flowing] = np.inf
        pressed = flowing & (root > 0)
        out[pressed] = shear_rate[pressed] * self.grain / root[pressed]
        return out

    def friction(self, inertial_number):
        """μ(I) = μ_s + Δμ I / (I₀ + I), the same as Δμ/(I₀/I + 1) without its 0/0 and ∞/∞."""
        i = np.asarray(inertial_number, dtype=float)
        return self.mu_s + self.delta_mu * np.where(np.isinf(i), 1.0, i / (self.i0 + np.where(np.isinf(i), 0.0, i)))

    def at_points(self, strain, stress, weights):
        """μ per constraint point from γ (n, s), λ (n, s) and the weights w_q."""
        shear_rate = np.linalg.norm(strain[:, 1:], axis=1) / (2.0 * weights)
        d = 2 if stress.shape[1] == 3 else 3
        return self.friction(self.inertial_number(shear_rate, stress[:, 0] * np.sqrt(2.0 / d)))
