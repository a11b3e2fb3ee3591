"""Anderson acceleration of the De Saxcé shift in Cadoux's fixed point
(:class:`Anderson`) and of the folded ADMM iteration (:class:`ADMMAnderson`,
:mod:`.inner.admm`).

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
ADMM_REGULARISATION = 1e-8   # ADMMAnderson: δ relative to the mean eigenvalue of ΔFᵀΔF
STILL = 1e-20                # ADMMAnderson: ‖f‖² ≤ STILL ‖G(x)‖², a step that did not move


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


class ADMMAnderson:
    """Type-II Anderson acceleration (Walker & Ni 2011) of the folded ADMM
    map x = (u, Wλ⁺) ↦ (u⁺, Wλ⁺⁺), u = ζ + y the Douglas–Rachford variable
    (ζ = Π_K(u), y = u − ζ) and Wλ⁺ the product the fold's shift is computed
    from, so that the mixed state is consistent (W is linear) and ζ stays in
    K.  Residuals f = G(x) − x are measured in the metric (Ξ⁻¹, Ξ); the last
    m differences ΔG, ΔF live in ring buffers with their Gram matrix updated
    one row per iteration (no product):
        θ = argmin ‖f − ΔF θ‖² + δ‖θ‖²,   x⁺ = G(x) − ΔG θ.
    Buffers are preallocated and swapped (fresh arrays cost page faults)."""

    def __init__(self, depth, xi, u, Wlam, comm):
        self.depth, self.comm, self.n = depth, comm, u.size
        size = 2 * self.n
        self.sqrt_w = np.sqrt(np.concatenate([1.0 / xi, xi]))
        self.dG = np.zeros((depth, size))         # ΔG, plain
        self.dF = np.zeros((depth, size))         # ΔF, scaled by √w
        self.gram = np.zeros((depth, depth))
        self.count, self.slot = 0, 0
        self.x = np.concatenate([u, Wlam])
        self.g, self.g_prev, self.f, self.f_prev, self.mixed = (np.empty(size) for _ in range(5))
        self.paired = False                       # a previous (g, f) exists

    def update(self, u_image, Wlam_image):
        """The mixed u from the image (u⁺, Wλ⁺) of the current state; the
        mixed Wλ⁺ is written into Wlam_image in place.  The u returned is
        valid until the next update."""
        n, g, f = self.n, self.g, self.f
        g[:n], g[n:] = u_image, Wlam_image
        np.subtract(g, self.x, out=f)
        f *= self.sqrt_w
        if not self.paired and self.comm.allreduce(float(f @ f)) <= STILL * self.comm.allreduce(float(g @ g)):
            self.x, self.g = g, self.x  # a step that did not move (the first from y = −Ξg/σ): no pair
            return g[:n]
        mixed = g
        if self.paired:
            j = self.slot
            np.subtract(g, self.g_prev, out=self.dG[j])
            np.subtract(f, self.f_prev, out=self.dF[j])
            self.count, self.slot = min(self.count + 1, self.depth), (j + 1) % self.depth
            k = self.count
            products = self.comm.allreduce(np.array([self.dF[:k] @ f, self.dF[:k] @ self.dF[j]]))
            self.gram[j, :k] = self.gram[:k, j] = products[1]
            normal = self.gram[:k, :k] + (ADMM_REGULARISATION * np.trace(self.gram[:k, :k]) / k
                                          * np.eye(k))
            theta = np.linalg.lstsq(normal, products[0], rcond=RCOND)[0]
            mixed = np.subtract(g, np.dot(theta, self.dG[:k], out=self.mixed), out=self.mixed)
        self.paired = True
        self.g_prev, self.g = g, self.g_prev
        self.f_prev, self.f = f, self.f_prev
        self.x = mixed
        Wlam_image[:] = mixed[n:]
        return mixed[:n]
