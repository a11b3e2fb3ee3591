"""Interior-point baseline: the primal fixed point (Alg. 3) with Clarabel.

Clarabel (open source) stands where the paper used MOSEK.  At fixed shift s
each step solves the primal SOCP (39), or (42) when Bi > 0:

    min ½uᵀAu − lᵀu + Bi Σ_q ‖(Hu + k)_T,q‖
    s.t. (Hu + k)_q + (s_q; 0) ∈ K_{1/μ}   for every constraint point q,

with A sparse as Clarabel's quadratic term (no Cholesky factor of A needed,
unlike the dual SOCP of §4.4.2), and the Bi term through auxiliary t_q ≥
‖(Hu + k)_T,q‖.  λ is read off the conic duals: A u = l + Hᵀλ (35a).
Serial only (Clarabel is a shared-memory solver).
"""

import clarabel
import numpy as np
import scipy.sparse as sp

from .. import options
from ..errors import ConvergenceError, InputError
from .cadoux import Progress, shift_mixing

PREFIX = "petgran_ip_"
VERBOSE = options.declare(PREFIX, "verbose", bool, False, "print Clarabel's iterations")
TOL_GAP = options.declare(PREFIX, "tol_gap", float, 1e-8, "Clarabel relative and absolute gap and "
                          "feasibility tolerance")


def _primal_socp(A, H, l, k, shift, mu, bi, s):
    """Clarabel data (P, q, A_c, b, cones) of (39)/(42); mu, bi scalars."""
    n_u, n_q = A.shape[0], H.shape[0] // s
    z0 = (k.reshape(n_q, s) + np.column_stack([shift, np.zeros((n_q, s - 1))]))
    rows_n = np.arange(n_q) * s
    blocks, rhs, cones = [], [], []
    if mu > 0:
        # (z_N, μ z_T) ∈ SOC with z = Hu + k + (s; 0)
        scale = np.tile(np.r_[1.0, np.full(s - 1, mu)], n_q)
        blocks.append(-sp.diags(scale) @ H)
        rhs.append(scale * z0.ravel())
        cones += [clarabel.SecondOrderConeT(s)] * n_q
    else:
        # K_{1/0} = {z_N ≥ 0}
        blocks.append(-H[rows_n])
        rhs.append(z0[:, 0])
        cones.append(clarabel.NonnegativeConeT(n_q))
    n_t = n_q if bi > 0 else 0
    if bi > 0:
        # (t_q, (Hu + k)_T,q) ∈ SOC: H's own row layout, its normal rows replaced by t_q
        tangential = np.ones(n_q * s)
        tangential[rows_n] = 0.0
        t_rows = sp.coo_matrix((-np.ones(n_q), (rows_n, np.arange(n_q))), shape=(n_q * s, n_q))
        blocks = [sp.hstack([b, sp.csr_matrix((b.shape[0], n_t))]) for b in blocks]
        blocks.append(sp.hstack([-sp.diags(tangential) @ H, t_rows]))
        rhs.append(tangential * k)
        cones += [clarabel.SecondOrderConeT(s)] * n_q
    P = sp.block_diag([sp.triu(A), sp.csr_matrix((n_t, n_t))]).tocsc()
    q = np.r_[-l, np.full(n_t, bi)]
    return P, q, sp.vstack(blocks).tocsc(), np.concatenate(rhs), cones


def _stress(z, n_q, s, mu, bi):
    """λ from the conic duals: λ = (z_N, μ z_T) (+ the Bi-term duals y_T)."""
    lam = np.zeros((n_q, s))
    if mu > 0:
        zz = z[: n_q * s].reshape(n_q, s)
        lam[:, 0], lam[:, 1:] = zz[:, 0], mu * zz[:, 1:]
        offset = n_q * s
    else:
        lam[:, 0] = z[:n_q]
        offset = n_q
    if bi > 0:
        lam[:, 1:] += z[offset:offset + n_q * s].reshape(n_q, s)[:, 1:]
    return lam


def solve_primal(A, H, l, k, law, mu, bi, test):
    """Alg. 3: s ← μ‖γ_T‖, u ← argmin of (39)/(42) at s, until the
    stopping residual (-petgran_residual) of (λ, γ) is below -petgran_tol."""
    if np.ndim(mu) or np.ndim(bi):
        raise InputError("the interior-point baseline needs a uniform mu and bi")
    progress = Progress("interior-point fixed point", test)
    mixing = shift_mixing(law.comm)()
    kind = progress.stats.residual_kind
    verbose, gap = options.read(VERBOSE), options.read(TOL_GAP)
    settings = clarabel.DefaultSettings()
    settings.verbose = verbose
    settings.tol_gap_rel = settings.tol_gap_abs = gap
    settings.tol_feas = gap
    n_q = law.n
    s = H.shape[0] // n_q
    gamma = k.copy()
    stats = progress.stats
    shift = np.zeros(n_q)
    lam = np.zeros((n_q, s))
    ip_iterations = 0
    for it in range(progress.test.max_it + 1):
        if it > 0 and progress.done(it, law.residual(kind, lam.ravel(), gamma)):
            break
        P, q, A_c, b, cones = _primal_socp(A, H, l, k, shift, mu, bi, s)
        solution = clarabel.DefaultSolver(P, q, A_c, b, cones, settings).solve()
        if str(solution.status) not in ("Solved", "AlmostSolved"):
            raise ConvergenceError(f"interior point (Clarabel) ended with status {solution.status} "
                                   f"at fixed-point iteration {it}")
        ip_iterations += solution.iterations
        u = np.asarray(solution.x)[: A.shape[0]]
        lam = _stress(np.asarray(solution.z), n_q, s, mu, bi)
        gamma = H @ u + k
        shift = mixing.update(shift, law.shift(gamma)[:, 0])
    if not stats.converged:
        raise progress.fail("", "raise -petgran_max_it or loosen -petgran_tol")
    stats.inner_iterations = ip_iterations
    return stats, u, lam, gamma
