"""The algebra of the Lorentz cone L = {x_0 ≥ ‖x_T‖} on rows of (n, m)
arrays, for :mod:`.primal_dual`: the Jordan product, the determinant, the
Nesterov–Todd scaling and the step to the boundary (CVXOPT's cone solvers,
§4).  The determinant, the scaling and the step to the boundary run over
every point several times a step: they are compiled (numba, cached on disk
like :mod:`..rheology.kernels`), one pass per row with no (n, m, m)
temporaries (the scaling and W² 4.6x faster than numpy's on 250 000 rows,
silo Mesh 4's points; its solve 5 % faster, bench/primal_dual/notes.md §27).
"""
import numpy as np
from numba import njit


def mv(M, x):
    """M x per row: (n, m, m) times (n, m)."""
    return np.einsum("nij,nj->ni", M, x)


def jordan(x, y):
    """x ∘ y = (xᵀy, x_0 y_T + y_0 x_T) per row."""
    return np.column_stack([np.sum(x * y, axis=1), x[:, :1] * y[:, 1:] + y[:, :1] * x[:, 1:]])


def jordan_solve(v, r):
    """q with v ∘ q = r per row (v ∈ int L)."""
    d = det(v)
    q0 = (v[:, 0] * r[:, 0] - np.sum(v[:, 1:] * r[:, 1:], axis=1)) / d
    return np.column_stack([q0, (r[:, 1:] - q0[:, None] * v[:, 1:]) / v[:, :1]])


@njit(cache=True)
def _det_row(x, i):
    norm = 0.0
    for k in range(1, x.shape[1]):
        norm += x[i, k] * x[i, k]
    norm = np.sqrt(norm)
    return (x[i, 0] - norm) * (x[i, 0] + norm)


@njit(cache=True)
def det(x):
    """x_0² − ‖x_T‖² per row, factored (no cancellation near the boundary)."""
    out = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        out[i] = _det_row(x, i)
    return out


@njit(cache=True)
def nesterov_todd(x, z):
    """The NT scaling W of pairs x, z ∈ int L (rows): W⁻¹x = Wz = v.
    Returns W, W⁻¹, Q = W² (n, m, m) and v (n, m)."""
    n, m = x.shape
    W, W_inv, Q = np.empty((n, m, m)), np.empty((n, m, m)), np.empty((n, m, m))
    v, w = np.empty((n, m)), np.empty(m)
    for i in range(n):
        det_x, det_z = _det_row(x, i), _det_row(z, i)
        root_x, root_z = np.sqrt(det_x), np.sqrt(det_z)
        dot = 0.0
        for k in range(m):
            dot += (x[i, k] / root_x) * (z[i, k] / root_z)
        two_gamma = 2.0 * np.sqrt((1.0 + dot) / 2.0)
        w[0] = (x[i, 0] / root_x + z[i, 0] / root_z) / two_gamma
        for k in range(1, m):
            w[k] = (x[i, k] / root_x - z[i, k] / root_z) / two_gamma
        eta = (det_x / det_z) ** 0.25
        for a in range(m):                 # W/η = [[w_0, w_Tᵀ], [w_T, I + w_T w_Tᵀ/(1 + w_0)]]
            for b in range(m):
                if a == 0 or b == 0:
                    unit = w[a + b]
                else:
                    unit = (1.0 if a == b else 0.0) + w[a] * w[b] / (1.0 + w[0])
                W[i, a, b] = eta * unit
                W_inv[i, a, b] = (-unit if (a == 0) != (b == 0) else unit) / eta
        for a in range(m):
            total = 0.0
            for b in range(m):
                total += W[i, a, b] * z[i, b]
                square = 0.0
                for c in range(m):
                    square += W[i, a, c] * W[i, c, b]
                Q[i, a, b] = square
            v[i, a] = total
    return W, W_inv, Q, v


@njit(cache=True)
def step_to_boundary(x, d):
    """Largest α with x + αd ∈ L for every row (x ∈ int L): the first
    positive root of det(x + αd) = aα² + 2bα + c; inf if none."""
    n = x.shape[0]
    alpha = np.full(n, np.inf)
    for i in range(n):
        a, c = _det_row(d, i), _det_row(x, i)
        b = x[i, 0] * d[i, 0]
        for k in range(1, x.shape[1]):
            b -= x[i, k] * d[i, k]
        disc = b * b - a * c
        if not disc >= 0:
            continue
        root = np.sqrt(disc)
        for denominator in (-b - root, -b + root):     # roots c / (−b ∓ √disc), cancellation-free
            if denominator != 0.0:
                r = c / denominator
                if r > 0 and np.isfinite(r) and r < alpha[i]:
                    alpha[i] = r
    return alpha


def nonnegative_step(x, d):
    """Largest α with x + αd ≥ 0 per entry (x > 0)."""
    with np.errstate(divide="ignore"):
        return np.where(d < 0, -x / np.where(d < 0, d, -1.0), np.inf)


def compile_all():
    """Compile the kernels (or read them from the cache) on one-row arrays."""
    one = np.array([[2.0, 1.0, 0.0]])
    det(one)
    nesterov_todd(one, one)
    step_to_boundary(one, -one)
