"""Pointwise Drucker-Prager rheology DP(mu, Bi) in vector form (paper §3.2).

A symmetric tensor sigma in S_d is represented by the vector
x = chi^{-1}(sigma) in R^s, s = d(d+1)/2 (3 for d = 2, 6 for d = 3), where chi
is the morphism of Definition 1.  chi is orthonormal (Property 1, eq. 11)
for the scalar product <sigma, tau> = sigma:tau / 2 on S_d, so norms,
projections and normal cones in R^s are those of S_d.  Component 0 is the
normal part x_N = Tr(sigma) / sqrt(2d) (eq. 12a); components 1: form the
tangential part x_T, with ||x_T|| = |Dev sigma| (eq. 12b).

A stress lam and a strain rate gamma = D(u) obey the rheology iff they satisfy
the disjunctive law (13) (Theorem 1), iff f_AC* vanishes (Theorem 2), iff
f_DS* vanishes (Theorem 3), and, when Bi = 0 < mu, iff the SOC
complementarity of Corollary 1 holds (Fischer-Burmeister function).

All functions act on arrays of stress vectors of shape (..., s), typically
(n, s); ``mu`` (friction coefficient), ``bi`` (yield stress, Bingham number)
and the positive step sizes ``xi`` are scalars or arrays broadcastable to
the leading shape (n,).  Inputs are never modified.
"""

import numpy as np

_STRESS_SIZES = {2: 3, 3: 6}
_SQRT3 = np.sqrt(3.0)


def _chi_basis(d):
    """Images chi(e_k) of the canonical basis of R^s, shape (s, d, d)."""
    size = stress_size(d)
    basis = np.zeros((size, d, d))
    if d == 2:
        basis[0] = np.eye(2)
        basis[1] = np.diag([1.0, -1.0])
        basis[2, 0, 1] = basis[2, 1, 0] = 1.0
    else:
        basis[0] = np.sqrt(2.0 / 3.0) * np.eye(3)
        basis[1] = np.diag([1.0, -1.0, 0.0])
        basis[2] = np.diag([-1.0, -1.0, 2.0]) / _SQRT3
        for k, (i, j) in enumerate([(0, 1), (0, 2), (1, 2)], start=3):
            basis[k, i, j] = basis[k, j, i] = 1.0
    return basis


def stress_size(d):
    """Number s(d) = d(d+1)/2 of components of a stress vector.

    Parameters
    ----------
    d : int
        Space dimension, 2 or 3.

    Returns
    -------
    int
        3 for d = 2, 6 for d = 3.
    """
    try:
        return _STRESS_SIZES[d]
    except KeyError:
        raise ValueError(f"space dimension d must be 2 or 3, got {d!r}") from None


_DIM_OF_SIZE = {size: d for d, size in _STRESS_SIZES.items()}
_CHI_BASIS = {d: _chi_basis(d) for d in _STRESS_SIZES}


def _points(x):
    """Check that ``x`` is an array of stress vectors; return it as floats."""
    x = np.asarray(x, dtype=float)
    if x.ndim == 0 or x.shape[-1] not in _DIM_OF_SIZE:
        raise ValueError(
            "stress vectors must have 3 (d=2) or 6 (d=3) components, "
            f"got an array of shape {x.shape}"
        )
    return x


def _parameter(value, name, x, positive=False):
    """Validate a material or step parameter and broadcast it to x.shape[:-1]."""
    value = np.asarray(value, dtype=float)
    bad = ~(value > 0) if positive else ~(value >= 0)
    if np.any(bad):
        sign = "positive" if positive else "non-negative"
        raise ValueError(f"{name} must be {sign}, got {float(value[bad].flat[0])}")
    return np.broadcast_to(value, x.shape[:-1])


def _norm_t(x):
    """Norm of the tangential part, shape x.shape[:-1]."""
    return np.linalg.norm(x[..., 1:], axis=-1)


def _ball_scale(norm, radius):
    """Factor mapping a vector of norm ``norm`` onto the ball of ``radius``."""
    outside = norm > radius
    return np.where(outside, radius / np.where(outside, norm, 1.0), 1.0)


def chi(x):
    """Tensor chi(x) of Definition 1.

    Parameters
    ----------
    x : array_like, shape (..., s)
        Stress vectors, s = 3 (d = 2) or 6 (d = 3).

    Returns
    -------
    ndarray, shape (..., d, d)
        Symmetric tensors; for d = 2, [[b, c], [c, -b]] + a I with
        x = (a; b, c), for d = 3 the 3x3 form of Definition 1.
    """
    x = _points(x)
    return np.einsum("...k,kij->...ij", x, _CHI_BASIS[_DIM_OF_SIZE[x.shape[-1]]])


def chi_inv(sigma):
    """Inverse chi^{-1} of Definition 1.

    Since chi is orthonormal (eq. 11), component k is <sigma, chi(e_k)>.

    Parameters
    ----------
    sigma : array_like, shape (..., d, d)
        Symmetric tensors, d = 2 or 3 (a non-symmetric input is mapped
        through its symmetric part).

    Returns
    -------
    ndarray, shape (..., s)
        Stress vectors.
    """
    sigma = np.asarray(sigma, dtype=float)
    d = sigma.shape[-1]
    if sigma.ndim < 2 or sigma.shape[-2] != d or d not in _CHI_BASIS:
        raise ValueError(f"expected (..., d, d) tensors with d = 2 or 3, got shape {sigma.shape}")
    return np.einsum("...ij,kij->...k", sigma, _CHI_BASIS[d]) / 2.0


def normal(x):
    """Normal part x_N = x[..., 0] (a view), eq. (12a)."""
    return _points(x)[..., 0]


def tangential(x):
    """Tangential part x_T = x[..., 1:] (a view), eq. (12b)."""
    return _points(x)[..., 1:]


def project_cone(x, mu, bi=0.0):
    """Orthogonal projection onto the truncated cone K_{mu,Bi} of eq. (16).

    K_{mu,Bi} = {x_N >= 0, ||x_T|| <= Bi + mu x_N} is the intersection of the
    shifted cone C = {||x_T|| <= Bi + mu x_N} (a cylinder if mu = 0) and the
    half-space x_N >= 0.  If Pi_C(x) has x_N >= 0 it is the answer; otherwise
    the projection lies on the base disk {x_N = 0, ||x_T|| <= Bi}, where it is
    (0, x_T min(1, Bi / ||x_T||)).  For x outside C, Pi_C(x) is the point of
    the conical surface with p_N = (x_N + mu (||x_T|| - Bi)) / (1 + mu^2) when
    p_N > 0; when p_N <= 0 (including the polar region of C, which projects
    onto its apex -Bi/mu <= 0) the disk is used.  This closed form covers
    every mu >= 0 without dividing by mu.

    Parameters
    ----------
    x : array_like, shape (..., s)
        Points to project.
    mu : float or array_like, shape (...)
        Friction coefficient, >= 0.
    bi : float or array_like, shape (...)
        Yield stress (Bingham number), >= 0.

    Returns
    -------
    ndarray, shape (..., s)
        Pi_{K_{mu,Bi}}(x); points of K are returned unchanged.
    """
    x = _points(x)
    mu = _parameter(mu, "friction coefficient mu", x)
    bi = _parameter(bi, "yield stress bi", x)
    x_n = x[..., 0]
    t = _norm_t(x)
    in_shifted_cone = t <= bi + mu * x_n
    surface_n = (x_n + mu * (t - bi)) / (1.0 + mu**2)
    to_surface = ~in_shifted_cone & (surface_n > 0)
    # On the surface branch t > 0 (t > Bi + mu x_N and x_N + mu (t - Bi) > 0).
    surface_scale = (bi + mu * surface_n) / np.where(to_surface, t, 1.0)
    scale = np.where(to_surface, surface_scale, _ball_scale(t, bi))
    projected = np.empty_like(x)
    projected[..., 0] = np.where(to_surface, surface_n, 0.0)
    projected[..., 1:] = x[..., 1:] * scale[..., None]
    inside = in_shifted_cone & (x_n >= 0)
    return np.where(inside[..., None], x, projected)


def de_saxce(gamma, mu):
    """De Saxcé change of variable, eq. (17).

    Parameters
    ----------
    gamma : array_like, shape (..., s)
        Strain-rate vectors D(u).
    mu : float or array_like, shape (...)
        Friction coefficient, >= 0.

    Returns
    -------
    ndarray, shape (..., s)
        gamma_hat = (gamma_N + mu ||gamma_T||; gamma_T).
    """
    gamma = _points(gamma)
    mu = _parameter(mu, "friction coefficient mu", gamma)
    gamma_hat = gamma.copy()
    gamma_hat[..., 0] += mu * _norm_t(gamma)
    return gamma_hat


def f_ac(lam, gamma, mu, bi=0.0, xi_n=1.0, xi_t=1.0):
    """Extended Alart-Curnier function f_AC* of Definition 2.

    Normal part Pi_{R+}(lam_N - xi_N gamma_N) - lam_N; tangential part
    Pi_{B(kappa)}(lam_T - xi_T gamma_T) - lam_T with the ball radius
    kappa = max(Bi + mu lam_N, 0).  It vanishes iff (lam, gamma) satisfies
    (13) (Theorem 2, eq. 15).

    Parameters
    ----------
    lam, gamma : array_like, shape (..., s)
        Stress and strain-rate vectors.
    mu, bi : float or array_like, shape (...)
        Friction coefficient and yield stress, >= 0.
    xi_n, xi_t : float or array_like, shape (...)
        Positive step sizes.

    Returns
    -------
    ndarray, shape (..., s)
    """
    lam, gamma = _points(lam), _points(gamma)
    mu = _parameter(mu, "friction coefficient mu", lam)
    bi = _parameter(bi, "yield stress bi", lam)
    xi_n = _parameter(xi_n, "step xi_n", lam, positive=True)
    xi_t = _parameter(xi_t, "step xi_t", lam, positive=True)
    lam_n, lam_t = lam[..., 0], lam[..., 1:]
    trial_t = lam_t - xi_t[..., None] * gamma[..., 1:]
    radius = np.maximum(bi + mu * lam_n, 0.0)
    residual = np.empty(np.broadcast_shapes(lam.shape, gamma.shape))
    residual[..., 0] = np.maximum(lam_n - xi_n * gamma[..., 0], 0.0) - lam_n
    scale = _ball_scale(np.linalg.norm(trial_t, axis=-1), radius)
    residual[..., 1:] = trial_t * scale[..., None] - lam_t
    return residual


def f_ds(lam, gamma, mu, bi=0.0, xi=1.0):
    """Extended De Saxcé function f_DS* of Definition 3, eq. (18).

    f_DS*(lam, gamma) = Pi_{K_{mu,Bi}}(lam - xi gamma_hat) - lam, with gamma_hat
    from eq. (17).  It vanishes iff (lam, gamma) satisfies (13) (Theorem 3,
    eq. 19).

    Parameters
    ----------
    lam, gamma : array_like, shape (..., s)
        Stress and strain-rate vectors.
    mu, bi : float or array_like, shape (...)
        Friction coefficient and yield stress, >= 0.
    xi : float or array_like, shape (...)
        Positive step size.

    Returns
    -------
    ndarray, shape (..., s)
    """
    lam = _points(lam)
    xi = _parameter(xi, "step xi", lam, positive=True)
    return project_cone(lam - xi[..., None] * de_saxce(gamma, mu), mu, bi) - lam


def _sqrt_sum_of_squares(x, y):
    """Spectral square root of x o x + y o y in the Lorentz cone algebra.

    z = x o x + y o y = (||x||^2 + ||y||^2, 2 (x_N x_T + y_N y_T)) has
    eigenvalues z_N -+ ||z_T|| and sqrt(z) = ((r1 + r2) / 2, z_T / (r1 + r2))
    with r_i the square roots of the eigenvalues.  The small eigenvalue is
    obtained as det(z) / (z_N + ||z_T||) with the cancellation-free identity
    det(z) = (det x + det y)^2 + 4 ||x_N y_T - y_N x_T||^2, det x = x_N^2 - ||x_T||^2,
    so it is never negative and is accurate where z is near the cone boundary.
    """
    x_n, x_t, y_n, y_t = x[..., 0], x[..., 1:], y[..., 0], y[..., 1:]
    x_tn, y_tn = np.linalg.norm(x_t, axis=-1), np.linalg.norm(y_t, axis=-1)
    z_n = x_n**2 + x_tn**2 + y_n**2 + y_tn**2
    z_t = 2.0 * (x_n[..., None] * x_t + y_n[..., None] * y_t)
    det_x = (x_n - x_tn) * (x_n + x_tn)
    det_y = (y_n - y_tn) * (y_n + y_tn)
    cross = x_n[..., None] * y_t - y_n[..., None] * x_t
    det_z = (det_x + det_y) ** 2 + 4.0 * np.sum(cross**2, axis=-1)
    large = z_n + np.linalg.norm(z_t, axis=-1)
    nonzero = large > 0
    small = np.where(nonzero, det_z / np.where(nonzero, large, 1.0), 0.0)
    root_sum = np.sqrt(small) + np.sqrt(large)
    root = np.empty(np.broadcast_shapes(x.shape, y.shape))
    root[..., 0] = root_sum / 2.0
    root[..., 1:] = z_t / np.where(nonzero, root_sum, 1.0)[..., None]
    return root


def fischer_burmeister(lam, gamma, mu, xi=1.0):
    """SOC Fischer-Burmeister function of Corollary 1 (Bi = 0).

    The law K_mu ∋ lam ⟂ gamma_hat ∈ K_{1/mu} is mapped to the Lorentz cone
    K_1 by x = (mu lam_N, lam_T), y = (yh_N, mu yh_T) with
    yh = xi gamma_hat (eq. 17), since x^T y = mu xi lam^T gamma_hat.  The result
    phi = x + y - sqrt(x o x + y o y), with the Jordan product
    x o x = (||x||^2, 2 x_N x_T) and the spectral square root, vanishes iff
    x, y ∈ K_1 and x^T y = 0, i.e. iff (lam, gamma) satisfies (13) with Bi = 0.

    Parameters
    ----------
    lam, gamma : array_like, shape (..., s)
        Stress and strain-rate vectors.
    mu : float or array_like, shape (...)
        Friction coefficient, > 0.
    xi : float or array_like, shape (...)
        Positive scaling of gamma_hat.

    Returns
    -------
    ndarray, shape (..., s)
    """
    lam = _points(lam)
    mu = _parameter(mu, "Fischer-Burmeister (Corollary 1) friction coefficient mu", lam,
                    positive=True)
    xi = _parameter(xi, "step xi", lam, positive=True)
    x = lam.copy()
    x[..., 0] *= mu
    y = xi[..., None] * de_saxce(gamma, mu)
    y[..., 1:] *= mu[..., None]
    return x + y - _sqrt_sum_of_squares(x, y)


def satisfies_law(lam, gamma, mu, bi=0.0, tol=1e-10):
    """Check the disjunctive rheology (13) pointwise, within ``tol``.

    With kappa = Bi + mu lam_N: lam ∈ K_{mu,Bi} (eq. 16, which contains (13b)),
    0 <= lam_N ⟂ gamma_N >= 0 (13c), and if ||gamma_T|| > tol,
    lam_T = -kappa gamma_T / ||gamma_T|| (13a).

    Parameters
    ----------
    lam, gamma : array_like, shape (..., s)
        Stress and strain-rate vectors.
    mu, bi : float or array_like, shape (...)
        Friction coefficient and yield stress, >= 0.
    tol : float
        Absolute tolerance of every (in)equality.

    Returns
    -------
    ndarray of bool, shape (...)
    """
    lam, gamma = _points(lam), _points(gamma)
    mu = _parameter(mu, "friction coefficient mu", lam)
    bi = _parameter(bi, "yield stress bi", lam)
    lam_n, gamma_n = lam[..., 0], gamma[..., 0]
    kappa = bi + mu * lam_n
    in_cone = (lam_n >= -tol) & (_norm_t(lam) <= kappa + tol)
    complementary = (gamma_n >= -tol) & (np.abs(lam_n * gamma_n) <= tol)
    gamma_tn = _norm_t(gamma)
    sliding = gamma_tn > tol
    direction = gamma[..., 1:] / np.where(sliding, gamma_tn, 1.0)[..., None]
    aligned = np.linalg.norm(lam[..., 1:] + kappa[..., None] * direction, axis=-1) <= tol
    return in_cone & complementary & (aligned | ~sliding)
