"""Compiled kernels of the inner loop's hot spots: the frictional law
(Bi = 0), the De Saxcé shift, the f_AC residual (any Bi) and the fused
vector updates of an APGD step.

Each pointwise kernel is the closed form of :mod:`.drucker_prager` written
as one loop over the points of an (n, s) array, s = 3 or 6, fused with the
max-norm reduction where the caller only needs the maximum, so that no
(n, s) temporary is made: numpy spends most of its time on the short last
axis (8-11x slower on silo Mesh 4, bench/README.md, ``scripts/bench_kernels.py``).
Compiled by numba on first use (about 1.5 s) and cached on disk
(``cache=True``); tests/test_rheology.py checks them against drucker_prager.
"""
import numpy as np
from numba import njit


@njit(cache=True)
def _max(largest, value):
    """max that keeps a NaN, as numpy's max does (a NaN residual must stop a solve)."""
    if largest != largest or not value <= largest:
        return value if largest == largest else largest
    return largest


@njit(cache=True)
def _cone_scaling(x_n, t, m):
    """Π_{K_μ} of a point with normal part x_n and ‖x_T‖ = t, as (p_N, factor
    of x_T): inside K the point is kept; elsewhere p_N = max((x_N + μt) /
    (1 + μ²), 0) and p_T = μ p_N x_T / t (rheology.project_cone at Bi = 0)."""
    if t <= m * x_n and x_n >= 0.0:
        return x_n, 1.0
    p_n = max((x_n + m * t) / (1.0 + m * m), 0.0)
    return p_n, (m * p_n / t if t > 0.0 else 1.0)


@njit(cache=True)
def _project_row(x, i, m):
    """In place: x[i] ← Π_{K_μ}(x[i]), μ = m."""
    t2 = 0.0
    for k in range(1, x.shape[1]):
        t2 += x[i, k] * x[i, k]
    x[i, 0], scale = _cone_scaling(x[i, 0], np.sqrt(t2), m)
    for k in range(1, x.shape[1]):
        x[i, k] *= scale


@njit(cache=True)
def project_friction_cone(x, mu):
    """In place: x[i] ← Π_{K_μi}(x[i]) for every point (eq. 16 with Bi = 0)."""
    for i in range(x.shape[0]):
        _project_row(x, i, mu[i])


@njit(cache=True)
def inner_residual(lam, gradient, xi, mu):
    """max_i ‖Π_K(λ_i − ξ_i g_i) − λ_i‖ (0 for no points)."""
    size = lam.shape[1]
    largest = 0.0
    for i in range(lam.shape[0]):
        t2 = 0.0
        for k in range(1, size):
            t2 += (lam[i, k] - xi[i] * gradient[i, k]) ** 2
        p_n, scale = _cone_scaling(lam[i, 0] - xi[i] * gradient[i, 0], np.sqrt(t2), mu[i])
        norm2 = (p_n - lam[i, 0]) ** 2
        for k in range(1, size):
            norm2 += ((lam[i, k] - xi[i] * gradient[i, k]) * scale - lam[i, k]) ** 2
        largest = _max(largest, norm2)
    return np.sqrt(largest)


@njit(cache=True)
def fischer_burmeister(lam, gamma, xi, mu):
    """max_i ‖φ_FB(λ_i, γ_i)‖ with rheology.fischer_burmeister's mapping to
    the Lorentz cone and its cancellation-free spectral square root."""
    size = lam.shape[1]
    x, y, z_t = np.empty(size), np.empty(size), np.empty(size)
    largest = 0.0
    for i in range(lam.shape[0]):
        m = mu[i]
        g_t2 = 0.0
        for k in range(1, size):
            g_t2 += gamma[i, k] * gamma[i, k]
        x[0] = m * lam[i, 0]
        y[0] = xi[i] * (gamma[i, 0] + m * np.sqrt(g_t2))
        x_t2 = y_t2 = cross2 = z_t2 = 0.0
        for k in range(1, size):
            x[k] = lam[i, k]
            y[k] = m * xi[i] * gamma[i, k]
            x_t2 += x[k] * x[k]
            y_t2 += y[k] * y[k]
        for k in range(1, size):
            cross = x[0] * y[k] - y[0] * x[k]
            cross2 += cross * cross
            z_t[k] = 2.0 * (x[0] * x[k] + y[0] * y[k])
            z_t2 += z_t[k] * z_t[k]
        x_tn, y_tn = np.sqrt(x_t2), np.sqrt(y_t2)
        z_n = x[0] * x[0] + x_t2 + y[0] * y[0] + y_t2
        det = (x[0] - x_tn) * (x[0] + x_tn) + (y[0] - y_tn) * (y[0] + y_tn)
        det_z = det * det + 4.0 * cross2
        large = z_n + np.sqrt(z_t2)
        small = det_z / large if large > 0.0 else 0.0
        root_sum = np.sqrt(small) + np.sqrt(large)
        divisor = root_sum if large > 0.0 else 1.0
        phi = x[0] + y[0] - root_sum / 2.0
        norm2 = phi * phi
        for k in range(1, size):
            phi = x[k] + y[k] - z_t[k] / divisor
            norm2 += phi * phi
        largest = _max(largest, norm2)
    return np.sqrt(largest)


@njit(cache=True)
def de_saxce_shift(gamma, mu, out):
    """out[i] = (μ_i‖γ_T,i‖; 0), the shift of Alg. 1, in one pass."""
    for i in range(gamma.shape[0]):
        t2 = 0.0
        for k in range(1, gamma.shape[1]):
            t2 += gamma[i, k] * gamma[i, k]
            out[i, k] = 0.0
        out[i, 0] = mu[i] * np.sqrt(t2)


@njit(cache=True)
def alart_curnier(lam, gamma, xi, mu, bi):
    """max_i ‖f_AC(λ_i, γ_i)‖ (rheology.f_ac with ξ_N = ξ_T = ξ_i, any Bi)."""
    size = lam.shape[1]
    largest = 0.0
    for i in range(lam.shape[0]):
        r_n = max(lam[i, 0] - xi[i] * gamma[i, 0], 0.0) - lam[i, 0]
        trial2 = 0.0
        for k in range(1, size):
            trial2 += (lam[i, k] - xi[i] * gamma[i, k]) ** 2
        trial_norm = np.sqrt(trial2)
        radius = max(bi[i] + mu[i] * lam[i, 0], 0.0)
        scale = radius / trial_norm if trial_norm > radius else 1.0
        norm2 = r_n * r_n
        for k in range(1, size):
            norm2 += ((lam[i, k] - xi[i] * gamma[i, k]) * scale - lam[i, k]) ** 2
        largest = _max(largest, norm2)
    return np.sqrt(largest)


# -- fused vector updates of the APGD step (inner.py), in the order of the
# PETSc calls they replace so that every iterate is the same to the last bit


@njit(cache=True)
def extrapolate(beta, lam, prev, Wlam, Wprev, c, y, Wy, gy):
    """y = λ + β(λ − λ_prev), Wy likewise, gy = Wy + c (flat arrays)."""
    for j in range(lam.shape[0]):
        y[j] = lam[j] + beta * (lam[j] - prev[j])
        Wy[j] = Wlam[j] + beta * (Wlam[j] - Wprev[j])
        gy[j] = Wy[j] + c[j]


@njit(cache=True)
def projected_step(step, base, gradient, metric, mu, x, d):
    """x = Π_K(base − ξ M gradient), d = x − base, on (n, s) arrays."""
    size = base.shape[1]
    for i in range(base.shape[0]):
        for k in range(size):
            x[i, k] = -step * (metric[i, k] * gradient[i, k]) + base[i, k]
        _project_row(x, i, mu[i])
        for k in range(size):
            d[i, k] = x[i, k] - base[i, k]



def compile_all():
    """Compile every kernel (or read it from the cache) on one-point arrays,
    so that the timings of a solve do not include it."""
    one, row = np.ones((1, 3)), np.ones(1)
    project_friction_cone(one.copy(), row)
    inner_residual(one, one, row, row)
    fischer_burmeister(one, one, row, row)
    alart_curnier(one, one, row, row, row)
    de_saxce_shift(one, row, np.empty((1, 3)))
    extrapolate(0.5, *(np.ones(3) for _ in range(8)))
    projected_step(0.5, one, one, one, row, np.empty((1, 3)), np.empty((1, 3)))
