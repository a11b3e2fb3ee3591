"""The law at the constraint points as complementarity pairs, for the interior point of :mod:`.primal_dual`.

A point law (``pairs``: its complementarity pairs per point, which the mean
complementarity counts) holds the pairs' free unknowns and gives the interior
point what one Newton step needs, point by point:

- ``start(g)``: the starting scalar pairs (a, b) and cone pairs (y, z) at γ = g;
- ``definitions(λ, g, a, b, y, z)``: the residuals of the pairs' definitions
  in terms of (λ, γ);
- ``pointwise(θ, Q, P_a, P_y, δγ)``: δλ (and the free unknowns' steps) from the
  linearised pairs, given δγ (θ = a/b, Q = W² of the Nesterov–Todd scaling):
  linear in (P_a, P_y, δγ), which gives D column by column;
- ``directions(...)`` and ``move(α, ...)``: the pairs' steps, and the step taken.

Coulomb's law in the Coulomb form (:class:`CoulombPoints`, Bingham's with
y_0 = Bi), the SOCQP at a frozen De Saxcé shift of the Cadoux form
(:class:`ShiftedPoints`), and cohesion as one more cone pair per point in
either (:class:`CohesivePoints`, :class:`ShiftedCohesivePoints`).
"""
import numpy as np

from .lorentz import mv


class CoulombPoints:
    """The law of (35) at the points as cone pairs (:mod:`.primal_dual`'s docstring):
    a = λ_N ⟂ b = ξγ_N (scalars), y = Gλ + Bi e ⟂ z = (t, ξγ_T) (cones), t
    free; G = diag(μ, 1, …).  Two pairs per point; λ_N couples into the
    tangential rows, so D is not symmetric.  Bingham's law (μ = 0 < Bi):
    the same pairs with y_0 = Bi, ‖λ_T‖ ≤ Bi."""
    pairs = 2

    def __init__(self, xi, mu, bi):
        self.xi, self.mu, self.bi = xi, mu, bi

    def start(self, g):
        n, s = g.shape
        self.t = self.xi * np.linalg.norm(g[:, 1:], axis=1) + 1.0
        e = np.eye(s)[0]
        return np.ones(n), np.ones(n), np.tile(e, (n, 1)), np.tile(e, (n, 1))

    def definitions(self, lam, g, a, b, y, z):
        """Residuals of a = λ_N, b = ξγ_N, y = Gλ + Bi e, z = (t, ξγ_T)."""
        r_y = y - lam
        r_y[:, 0] = y[:, 0] - self.mu * lam[:, 0] - self.bi
        r_z = z - self.xi[:, None] * g
        r_z[:, 0] = z[:, 0] - self.t
        return a - lam[:, 0], b - self.xi * g[:, 0], r_y, r_z

    def pointwise(self, theta, Q, P_a, P_y, dg):
        """δλ and δt of every point from its linearised equations, given δγ:
        δλ_N + θ ξδγ_N = P_a (θ = a/b) and Gδλ + Q (δt, ξδγ_T) = P_y (Q = W²)."""
        xi, mu = self.xi, self.mu
        dlam = np.empty_like(dg)
        dlam[:, 0] = P_a - theta * xi * dg[:, 0]
        xi_gt = xi[:, None] * dg[:, 1:]
        dt = (P_y[:, 0] - mu * dlam[:, 0] - np.sum(Q[:, 0, 1:] * xi_gt, axis=1)) / Q[:, 0, 0]
        dlam[:, 1:] = P_y[:, 1:] - Q[:, 1:, 0] * dt[:, None] - mv(Q[:, 1:, 1:], xi_gt)
        return dlam, dt

    def directions(self, dlam, dt, dg, r):
        r_a, r_b, r_y, r_z = r
        dy = dlam.copy()
        dy[:, 0] *= self.mu
        dz = self.xi[:, None] * dg
        dz[:, 0] = dt
        return dlam[:, 0] - r_a, self.xi * dg[:, 0] - r_b, dy - r_y, dz - r_z

    def move(self, alpha, dt):
        self.t += alpha * dt


class ShiftedPoints:
    """The SOCQP (37) at a frozen De Saxcé shift s: y = Gλ ∈ L ⟂ z = (ξ(γ_N +
    s)/μ, ξγ_T) ∈ L, i.e. λ ∈ K_μ ⟂ γ + (s; 0) ∈ K_{1/μ} (Lemma 1), G =
    diag(μ, 1, …), μ > 0 = Bi.  Convex: one pair per point and D = ξ G⁻¹ Q
    G⁻¹ symmetric positive definite, so K is factored by Cholesky."""
    pairs = 1

    def __init__(self, xi, mu, shift):
        self.xi, self.mu, self.shift = xi, mu, shift

    def start(self, g):
        n, s = g.shape
        self.g_inv = np.ones((n, s))
        self.g_inv[:, 0] = 1.0 / self.mu
        e = np.eye(s)[0]
        return np.empty(0), np.empty(0), np.tile(e, (n, 1)), np.tile(e, (n, 1))

    def _partner(self, g):
        """(ξ(g_N + s)/μ, ξg_T) for γ or, with s = 0, for δγ."""
        return self.xi[:, None] * self.g_inv * g

    def definitions(self, lam, g, a, b, y, z):
        shifted = g.copy()
        shifted[:, 0] += self.shift
        return a, b, y - lam / self.g_inv, z - self._partner(shifted)

    def pointwise(self, theta, Q, P_a, P_y, dg):
        """δλ = G⁻¹ (P_y − Q δz), δz the partner of δγ."""
        return self.g_inv * (P_y - mv(Q, self._partner(dg))), None

    def directions(self, dlam, dt, dg, r):
        r_a, r_b, r_y, r_z = r
        return r_a, r_b, dlam / self.g_inv - r_y, self._partner(dg) - r_z

    def move(self, alpha, dt):
        pass


class BinghamPair:
    """Cohesion at a point as a cone pair: y_b = (Bi, λ_b) ⟂ z_b = (t_b, ξγ_T),
    t_b free, λ_b ∈ R^{s-1} the tangential stress the Bi disc carries (its
    normal cone: λ_b = −Bi γ_T/‖γ_T‖ where γ_T ≠ 0, ‖λ_b‖ ≤ Bi where γ_T = 0;
    Clarabel's (42) in cone pairs).  Its rows follow a point law's own
    (:class:`_Cohesion`)."""

    def __init__(self, xi, bi):
        self.xi, self.bi = xi, bi

    def start(self, g):
        self.t = self.xi * np.linalg.norm(g[:, 1:], axis=1) + 1.0
        self.lam = np.zeros((len(g), g.shape[1] - 1))

    def definitions(self, g, y, z):
        """Residuals of y_b = (Bi, λ_b), z_b = (t_b, ξγ_T)."""
        return (y - np.column_stack([self.bi, self.lam]),
                z - np.column_stack([self.t, self.xi[:, None] * g[:, 1:]]))

    def pointwise(self, Q, P_y, dg):
        """(δt_b, δλ_b) from (0, δλ_b) + Q (δt_b, ξδγ_T) = P_y (Bi is fixed)."""
        xi_gt = self.xi[:, None] * dg[:, 1:]
        dt = (P_y[:, 0] - np.sum(Q[:, 0, 1:] * xi_gt, axis=1)) / Q[:, 0, 0]
        return dt, P_y[:, 1:] - Q[:, 1:, 0] * dt[:, None] - mv(Q[:, 1:, 1:], xi_gt)

    def directions(self, dt, dlam, dg, r_y, r_z):
        return (np.column_stack([np.zeros(len(dg)), dlam]) - r_y,
                np.column_stack([dt, self.xi[:, None] * dg[:, 1:]]) - r_z)

    def move(self, alpha, dt, dlam):
        self.t += alpha * dt
        self.lam += alpha * dlam


class _Cohesion:
    """Friction with cohesion (μ > 0 and Bi > 0 at every point): the yield set
    is K_μ plus the disc ‖λ_T‖ ≤ Bi, so λ = λ_c + (0, λ_b), the frictional
    point law of the class this is mixed into on λ_c and a
    :class:`BinghamPair` (``self.cohesion``) on λ_b; both parts flow along
    −γ_T, or γ_T = 0.  Cone rows: the frictional ones, then the Bingham ones."""

    def _frictional(self, lam, lam_b):
        """λ_c (or δλ_c) = λ − (0, λ_b)."""
        part = lam.copy()
        part[:, 1:] -= lam_b
        return part

    def start(self, g):
        a, b, y, z = super().start(g)
        self.cohesion.start(g)
        return a, b, np.concatenate([y, y]), np.concatenate([z, z])

    def definitions(self, lam, g, a, b, y, z):
        n = len(g)
        r_a, r_b, r_yc, r_zc = super().definitions(self._frictional(lam, self.cohesion.lam), g, a, b, y[:n], z[:n])
        r_yb, r_zb = self.cohesion.definitions(g, y[n:], z[n:])
        return r_a, r_b, np.concatenate([r_yc, r_yb]), np.concatenate([r_zc, r_zb])

    def pointwise(self, theta, Q, P_a, P_y, dg):
        n = len(dg)
        dlam, dt = super().pointwise(theta, Q[:n], P_a, P_y[:n], dg)
        dt_b, dlam_b = self.cohesion.pointwise(Q[n:], P_y[n:], dg)
        dlam[:, 1:] += dlam_b
        return dlam, (dt, dt_b, dlam_b)

    def directions(self, dlam, extra, dg, r):
        n = len(dg)
        dt, dt_b, dlam_b = extra
        r_a, r_b, r_y, r_z = r
        da, db, dyc, dzc = super().directions(self._frictional(dlam, dlam_b), dt, dg, (r_a, r_b, r_y[:n], r_z[:n]))
        dyb, dzb = self.cohesion.directions(dt_b, dlam_b, dg, r_y[n:], r_z[n:])
        return da, db, np.concatenate([dyc, dyb]), np.concatenate([dzc, dzb])

    def move(self, alpha, extra):
        dt, dt_b, dlam_b = extra
        super().move(alpha, dt)
        self.cohesion.move(alpha, dt_b, dlam_b)


class CohesivePoints(_Cohesion, CoulombPoints):
    """The Coulomb form with cohesion: :class:`CoulombPoints` (Bi = 0) on λ_c,
    the Bingham pair on λ_b; three pairs per point."""
    pairs = 3

    def __init__(self, xi, mu, bi):
        super().__init__(xi, mu, np.zeros_like(bi))
        self.cohesion = BinghamPair(xi, bi)


class ShiftedCohesivePoints(_Cohesion, ShiftedPoints):
    """The SOCQP at a frozen shift with cohesion: :class:`ShiftedPoints` on
    λ_c, the Bingham pair on λ_b.  Still convex: D is ξG⁻¹QG⁻¹ plus ξ times
    the Schur complement of the pair's Q_00 in its tangential block,
    symmetric positive definite."""
    pairs = 2

    def __init__(self, xi, mu, bi, shift):
        super().__init__(xi, mu, shift)
        self.cohesion = BinghamPair(xi, bi)
