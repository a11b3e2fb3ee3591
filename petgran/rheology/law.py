"""The Drucker–Prager law at the constraint points a rank owns.

The seam between rheology and solvers (as in So-bogus): a solver only sees
an operator W and this law, which projects, shifts and measures residuals
on the owned blocks of PETSc vectors, reducing over ranks.  The inner
loop's pointwise work goes through the compiled :mod:`kernels` (Bi = 0;
the f_AC residual for any Bi), the rest through :mod:`rheology`.

γ at point q is the *weighted* strain rate 2 w_q χ⁻¹(D(u)(x_q)) (H's rows);
residuals use ξ_q = η_r / (2 w_q), so that ξ_q γ_q = η_r D(u)(x_q) is a
stress (η_r = 2/Re, the viscous stress of a unit strain rate) and every
residual below is in the stress units of the problem.
"""
import numpy as np
from mpi4py import MPI

from . import drucker_prager as rheology
from . import kernels

RESIDUALS = ("fischer_burmeister", "alart_curnier")   # the stopping residuals (max over points)


class Law:
    def __init__(self, mu, bi, weights, stress_scale, comm):
        """mu, bi: friction and Bingham number per owned point (arrays or
        floats); weights: w_q of the owned points; stress_scale: η_r."""
        self.n = len(weights)
        self.mu = np.broadcast_to(np.asarray(mu, dtype=float), (self.n,)).copy()
        self.bi = np.broadcast_to(np.asarray(bi, dtype=float), (self.n,)).copy()
        if (self.mu < 0).any() or (self.bi < 0).any():
            raise ValueError("friction coefficient and Bingham number must be non-negative")
        self.frictional = bool((self.bi == 0).all())   # Bi = 0: the compiled kernels
        self.weights = np.asarray(weights, dtype=float)
        self.xi = stress_scale / (2.0 * self.weights)
        self.comm = comm.tompi4py() if hasattr(comm, "tompi4py") else comm
        # φ_FB needs Bi = 0 and μ > 0 on every rank: decided once, not at every residual
        self.fb_defined = self.comm.allreduce(bool(self.frictional and (self.mu > 0).all()), op=MPI.LAND)

    def set_friction(self, mu):
        """New friction coefficients at the owned points (μ(I), explicit per time
        step); the law keeps its kind (frictional, FB defined) only if μ stays positive."""
        mu = np.broadcast_to(np.asarray(mu, dtype=float), (self.n,))
        if (mu < 0).any():
            raise ValueError("friction coefficient must be non-negative")
        if self.fb_defined and not self.comm.allreduce(bool((mu > 0).all()), op=MPI.LAND):
            raise ValueError("the Fischer-Burmeister residual needs mu > 0 at every point")
        self.mu[:] = mu

    def _blocks(self, vec_or_array):
        array = vec_or_array.array if hasattr(vec_or_array, "array") else vec_or_array
        return array.reshape(self.n, -1)

    def project(self, x):
        """In place: x ← Π_K(x) on every owned point (eq. 16)."""
        blocks = self._blocks(x)
        if self.frictional:
            kernels.project_friction_cone(blocks, self.mu)
        else:
            blocks[:] = rheology.project_cone(blocks, self.mu, self.bi)

    def projected_step(self, step, base, gradient, metric, x, d):
        """x ← Π_K(base − ξ M gradient), d ← x − base (Vecs; M = diag(metric))."""
        if self.frictional:
            kernels.projected_step(step, *(self._blocks(u) for u in (base, gradient, metric)), self.mu,
                                   self._blocks(x), self._blocks(d))
            return
        trial = self._blocks(base) - step * (self._blocks(metric) * self._blocks(gradient))
        self._blocks(x)[:] = rheology.project_cone(trial, self.mu, self.bi)
        d.waxpy(-1.0, base, x)

    def shift(self, gamma, out=None):
        """(s; 0) with s = μ‖γ_T‖ (Alg. 1), as an array of owned blocks
        (``out`` if given)."""
        blocks = self._blocks(gamma)
        out = np.empty_like(blocks) if out is None else out
        kernels.de_saxce_shift(blocks, self.mu, out)
        return out

    def weight_metric(self):
        """w̄ / w_q per owned point, w̄ the mean weight over all ranks."""
        total = self.comm.allreduce(float(self.weights.sum()))
        count = self.comm.allreduce(self.n)
        return (total / count) / self.weights

    def global_max(self, local):
        """Max over ranks of per-point values or of a rank's own maximum (≥ 0; 0 for no points)."""
        return self.comm.allreduce(float(np.max(local, initial=0.0)), op=MPI.MAX)

    def inner_residual(self, lam, gradient):
        """max_q ‖Π_K(λ_q − ξ_q g_q) − λ_q‖: zero at the SOCQP optimum (37/43)."""
        lb, gb = self._blocks(lam), self._blocks(gradient)
        if self.frictional:
            return self.global_max(kernels.inner_residual(lb, gb, self.xi, self.mu))
        step = rheology.project_cone(lb - self.xi[:, None] * gb, self.mu, self.bi) - lb
        return self.global_max(np.linalg.norm(step, axis=1))

    def alart_curnier(self, lam, gamma):
        """max_q ‖f_AC(λ_q, γ_q)‖ (Def. 2), the outer stopping criterion."""
        return self.global_max(kernels.alart_curnier(self._blocks(lam), self._blocks(gamma),
                                                     self.xi, self.mu, self.bi))

    def de_saxce(self, lam, gamma):
        """max_q ‖f_DS(λ_q, γ_q)‖ (Def. 3)."""
        f = rheology.f_ds(self._blocks(lam), self._blocks(gamma), self.mu, self.bi, xi=self.xi)
        return self.global_max(np.linalg.norm(f, axis=1))

    def residual(self, kind, lam, gamma):
        """The stopping residual named by -petgran_residual."""
        if kind == "fischer_burmeister":
            value = self.fischer_burmeister(lam, gamma)
            if value is None:
                raise ValueError("the Fischer-Burmeister residual needs Bi = 0 and mu > 0; "
                                 "use -petgran_residual alart_curnier")
            return value
        return self.alart_curnier(lam, gamma)

    def fischer_burmeister(self, lam, gamma):
        """max_q ‖φ_FB(λ_q, γ_q)‖ (§6.4); None where it is not defined
        (Bi > 0 or μ = 0 somewhere)."""
        if not self.fb_defined:
            return None
        return self.global_max(kernels.fischer_burmeister(self._blocks(lam), self._blocks(gamma),
                                                          self.xi, self.mu))
