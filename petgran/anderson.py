"""Anderson acceleration of the De Saxcé shift in Cadoux's fixed point.

The outer loop of Alg. 1 is a fixed point s = G(s), G(s) = μ‖γ_T(λ(s))‖:
plain iteration (s ← G(s)) oscillates on the silo and relaxation
(s ← (1 − ω)s + ωG(s)) converges only linearly, slowly as μ grows.
Anderson's type-II mixing (Walker & Ni 2011) combines the last m iterates:
with f_k = G(s_k) − s_k and the differences ΔS, ΔF of the last m pairs,

    θ = argmin ‖f_k − ΔF θ‖² + δ ‖θ‖²,   s_{k+1} = s_k + ω f_k − (ΔS + ω ΔF) θ,

which is the relaxed update when m = 0 (or δ → ∞).  δ = ρ · tr(ΔFᵀΔF)/m,
ρ ≥ 0 relative to the mean eigenvalue (Tikhonov, as in the regularised
nonlinear acceleration of Scieur, d'Aspremont & Bach 2016;
``-petgran_anderson_regularisation``, default 0): near the tolerance the
inexact inner solves leave ΔF ill-conditioned and θ large (silo,
V = 40000: |θ_i| up to 18).  Shifts are kept non-negative (they
are norms); the history is cleared when the residual ‖f‖ grows by more than
RESTART_GROWTH, which falls back on the relaxed update (a safeguard).
Vectors hold the owned points; inner products are summed over ranks.
"""
import numpy as np

RESTART_GROWTH = 2.0
RCOND = 1e-10


class Anderson:
    def __init__(self, depth, relaxation, comm, regularisation=0.0):
        self.depth, self.omega, self.comm = depth, relaxation, comm
        self.regularisation = regularisation
        self.s_hist, self.f_hist = [], []
        self.best = np.inf

    def _gram(self, columns, f):
        """ΔFᵀΔF and ΔFᵀf summed over ranks."""
        local = np.array([[a @ b for b in columns] for a in columns] + [[a @ f for a in columns]])
        return self.comm.allreduce(local)

    def update(self, s, target):
        """The next shift from s_k (None on the first call) and G(s_k)."""
        if s is None:
            return target.copy()
        f = (target - s).ravel()
        norm = np.sqrt(self.comm.allreduce(float(f @ f)))
        if norm > RESTART_GROWTH * self.best:
            self.s_hist, self.f_hist = [], []
        self.best = min(self.best, norm)
        self.s_hist.append(s.ravel().copy())
        self.f_hist.append(f.copy())
        if len(self.s_hist) > self.depth + 1:
            self.s_hist.pop(0)
            self.f_hist.pop(0)
        step = s.ravel() + self.omega * f
        if len(self.f_hist) > 1:
            dS = [b - a for a, b in zip(self.s_hist[:-1], self.s_hist[1:])]
            dF = [b - a for a, b in zip(self.f_hist[:-1], self.f_hist[1:])]
            gram = self._gram(dF, f)
            normal = gram[:-1] + self.regularisation * np.trace(gram[:-1]) / len(dF) * np.eye(len(dF))
            theta = np.linalg.lstsq(normal, gram[-1], rcond=RCOND)[0]
            for t, ds, df in zip(theta, dS, dF):
                step -= t * (ds + self.omega * df)
        return np.maximum(step, 0.0).reshape(s.shape)
