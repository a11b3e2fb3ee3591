"""Checks of petgran.rheology against the statements of the paper's §3.2.

Property 1-2 (chi), the projection onto K_{mu,Bi} (eq. 16), and the
equivalences of Theorems 1-3 and Corollary 1 on sampled solution and
non-solution pairs of every regime.
"""

import numpy as np
import pytest

from petgran.rheology import kernels
from petgran.rheology import drucker_prager as rh

DIMS = [2, 3]
N_POINTS = 2000
XIS = [0.1, 1.0, 7.0]
XI_PAIRS = [(1.0, 1.0), (0.1, 5.0), (7.0, 0.3)]
ZERO = 1e-11  # residual norm counted as zero on constructed solutions
NONZERO = 1e-8  # residual norm required on constructed non-solutions
ROUNDING = 1e-12


def rng_for(d, salt):
    return np.random.default_rng(1000 * d + salt)


def norms(x):
    return np.linalg.norm(x, axis=-1)


def stack(x_n, x_t):
    return np.concatenate([np.asarray(x_n, float)[:, None], x_t], axis=1)


def unit_vectors(rng, n, m):
    v = rng.normal(size=(n, m))
    return v / norms(v)[:, None]


def orthogonal_unit_vectors(rng, e):
    v = rng.normal(size=e.shape)
    v -= np.sum(v * e, axis=1)[:, None] * e
    return v / norms(v)[:, None]


def parameters(rng, n, families):
    """Per-point (mu, bi) drawn from the named families."""
    draws = {
        "cone": lambda k: (rng.uniform(0.1, 2.0, k), np.zeros(k)),
        "truncated": lambda k: (rng.uniform(0.1, 2.0, k), rng.uniform(0.1, 1.0, k)),
        "cylinder": lambda k: (np.zeros(k), rng.uniform(0.1, 1.0, k)),
        "ray": lambda k: (np.zeros(k), np.zeros(k)),
    }
    sizes = np.full(len(families), n // len(families))
    sizes[: n % len(families)] += 1
    mus, bis = zip(*(draws[f](k) for f, k in zip(families, sizes)))
    return np.concatenate(mus), np.concatenate(bis)


def in_cone(z, mu, bi, slack=ROUNDING):
    return (z[:, 0] >= -slack) & (norms(z[:, 1:]) <= bi + mu * z[:, 0] + slack)


def sample_in_cone(rng, n, s, mu, bi):
    """Points of K_{mu,Bi}, a fifth of them on its boundary."""
    z_n = rng.exponential(1.0, n) * (rng.random(n) > 0.1)
    radius = (bi + mu * z_n) * np.minimum(rng.uniform(0.0, 1.25, n), 1.0)
    return stack(z_n, radius[:, None] * unit_vectors(rng, n, s - 1))


def random_points(rng, n, s):
    return 3.0 * rng.normal(size=(n, s))


# --------------------------------------------------------------------------- chi


def test_stress_size():
    assert rh.stress_size(2) == 3
    assert rh.stress_size(3) == 6
    for d in (1, 4):
        with pytest.raises(ValueError):
            rh.stress_size(d)


def test_chi_definition_1_explicit():
    np.testing.assert_allclose(rh.chi([1.0, 2.0, 3.0]), [[3.0, 3.0], [3.0, -1.0]])
    a, b, c, d, e, f = 1.0, 2.0, 3.0, 4.0, 5.0, 6.0
    expected = np.array(
        [
            [b - c / np.sqrt(3), d, e],
            [d, -b - c / np.sqrt(3), f],
            [e, f, 2 * c / np.sqrt(3)],
        ]
    ) + np.sqrt(2 / 3) * a * np.eye(3)
    np.testing.assert_allclose(rh.chi([a, b, c, d, e, f]), expected)


@pytest.mark.parametrize("d", DIMS)
def test_chi_is_orthonormal_isomorphism(d):
    rng = rng_for(d, 1)
    s = rh.stress_size(d)
    x, y = rng.normal(size=(2, N_POINTS, s))
    cx, cy = rh.chi(x), rh.chi(y)
    assert cx.shape == (N_POINTS, d, d)
    np.testing.assert_array_equal(cx, np.swapaxes(cx, -1, -2))
    # Property 1, eq. (11): x.y = <chi(x), chi(y)> = chi(x):chi(y)/2
    tensor_product = np.einsum("nij,nij->n", cx, cy) / 2
    np.testing.assert_allclose(np.sum(x * y, axis=1), tensor_product, atol=1e-12)
    np.testing.assert_allclose(rh.chi_inv(cx), x, atol=1e-12)
    sym = rng.normal(size=(N_POINTS, d, d))
    sym = sym + np.swapaxes(sym, -1, -2)
    np.testing.assert_allclose(rh.chi(rh.chi_inv(sym)), sym, atol=1e-12)


@pytest.mark.parametrize("d", DIMS)
def test_chi_normal_and_tangential_parts(d):
    rng = rng_for(d, 2)
    x = rng.normal(size=(N_POINTS, rh.stress_size(d)))
    sigma = rh.chi(x)
    trace = np.trace(sigma, axis1=-2, axis2=-1)
    dev = sigma - trace[:, None, None] * np.eye(d) / d
    # (12a) Tr(sigma)/sqrt(2d) = sigma_N ; (12b) |Dev sigma| = ||sigma_T||, |s| = sqrt(s:s/2)
    np.testing.assert_allclose(trace / np.sqrt(2 * d), rh.normal(x), atol=1e-12)
    dev_norm = np.sqrt(np.einsum("nij,nij->n", dev, dev) / 2)
    np.testing.assert_allclose(dev_norm, norms(rh.tangential(x)), atol=1e-12)


def test_chi_rejects_bad_sizes():
    with pytest.raises(ValueError):
        rh.chi(np.zeros((5, 4)))
    with pytest.raises(ValueError):
        rh.chi_inv(np.zeros((5, 4, 4)))


# -------------------------------------------------------------------- projection

GENERIC = ["cone", "truncated", "cylinder", "ray"]


@pytest.mark.parametrize("d", DIMS)
def test_projection_characterisation(d):
    rng = rng_for(d, 3)
    s = rh.stress_size(d)
    mu, bi = parameters(rng, N_POINTS, GENERIC)
    x = random_points(rng, N_POINTS, s)
    x_before = x.copy()
    p = rh.project_cone(x, mu, bi)
    np.testing.assert_array_equal(x, x_before)
    assert np.all(np.isfinite(p))
    assert np.all(in_cone(p, mu, bi))
    np.testing.assert_allclose(rh.project_cone(p, mu, bi), p, atol=ROUNDING)
    # variational inequality (x - Pi x).(z - Pi x) <= 0 for all z in K: this characterises Pi
    for _ in range(3):
        z = sample_in_cone(rng, N_POINTS, s, mu, bi)
        assert np.max(np.sum((x - p) * (z - p), axis=1)) <= 1e-10
    # nonexpansive
    y = random_points(rng, N_POINTS, s)
    q = rh.project_cone(y, mu, bi)
    assert np.all(norms(p - q) <= norms(x - y) + ROUNDING)


@pytest.mark.parametrize("d", DIMS)
def test_projection_leaves_cone_points_unchanged(d):
    rng = rng_for(d, 4)
    mu, bi = parameters(rng, N_POINTS, GENERIC)
    z = sample_in_cone(rng, N_POINTS, rh.stress_size(d), mu, bi)
    p = rh.project_cone(z, mu, bi)
    np.testing.assert_allclose(p, z, atol=1e-14)  # boundary points are in K up to rounding
    strictly_inside = in_cone(z, mu, bi, slack=-1e-9)
    assert np.count_nonzero(strictly_inside) > N_POINTS // 2
    np.testing.assert_array_equal(p[strictly_inside], z[strictly_inside])


# (mu, bi, (x_N, ||x_T||), (p_N, ||p_T||)) in the half-plane spanned by e_N and x_T
HAND_CASES = {
    "interior": (1.0, 1.0, (1.0, 0.5), (1.0, 0.5)),
    "conical_face": (1.0, 1.0, (1.0, 4.0), (2.0, 3.0)),
    "conical_face_bi0": (1.0, 0.0, (0.0, 2.0), (1.0, 1.0)),
    "planar_base": (1.0, 1.0, (-2.0, 0.5), (0.0, 0.5)),
    "below_base_inside_shifted_cone": (1.0, 1.0, (-0.5, 0.2), (0.0, 0.2)),
    "circular_edge": (1.0, 1.0, (-1.0, 1.5), (0.0, 1.0)),
    "polar_of_shifted_cone_to_edge": (1.0, 1.0, (-5.0, 3.0), (0.0, 1.0)),
    "polar_of_shifted_cone_to_base": (1.0, 1.0, (-5.0, 0.5), (0.0, 0.5)),
    "below_shifted_apex_axis": (1.0, 1.0, (-3.0, 0.0), (0.0, 0.0)),
    "apex_polar": (1.0, 0.0, (-2.0, 1.0), (0.0, 0.0)),
    "apex_polar_steep": (2.0, 0.0, (-1.0, 0.4), (0.0, 0.0)),
    "apex_axis": (1.0, 0.0, (-1.0, 0.0), (0.0, 0.0)),
    "axis_inside": (0.5, 1.0, (2.0, 0.0), (2.0, 0.0)),
    "cylinder_side": (0.0, 1.0, (2.0, 3.0), (2.0, 1.0)),
    "cylinder_inside": (0.0, 1.0, (2.0, 0.5), (2.0, 0.5)),
    "cylinder_base": (0.0, 1.0, (-1.0, 0.5), (0.0, 0.5)),
    "cylinder_edge": (0.0, 1.0, (-1.0, 3.0), (0.0, 1.0)),
    "ray_below": (0.0, 0.0, (-1.0, 2.0), (0.0, 0.0)),
    "ray_below_axis": (0.0, 0.0, (-1.0, 0.0), (0.0, 0.0)),
    "ray_above": (0.0, 0.0, (3.0, 2.0), (3.0, 0.0)),
}


@pytest.mark.parametrize("d", DIMS)
@pytest.mark.parametrize("case", sorted(HAND_CASES))
def test_projection_hand_cases(d, case):
    mu, bi, (x_n, x_t), (p_n, p_t) = HAND_CASES[case]
    e = unit_vectors(rng_for(d, 5), 1, rh.stress_size(d) - 1)[0]
    p = rh.project_cone(np.r_[x_n, x_t * e][None], mu, bi)
    np.testing.assert_allclose(p[0], np.r_[p_n, p_t * e], atol=1e-14)


def test_projection_degenerate_ray_never_returns_negative_pressure():
    x = np.array([[-1.0, 0.0, 0.0], [-1.0, 2.0, -3.0]])
    np.testing.assert_array_equal(rh.project_cone(x, 0.0, 0.0), np.zeros_like(x))
    np.testing.assert_array_equal(rh.project_cone(x, 0.0), np.zeros_like(x))


@pytest.mark.parametrize("d", DIMS)
def test_projection_per_point_parameters_match_scalar_calls(d):
    rng = rng_for(d, 6)
    n = 60
    mu, bi = parameters(rng, n, GENERIC)
    x = random_points(rng, n, rh.stress_size(d))
    batch = rh.project_cone(x, mu, bi)
    for i in range(n):
        np.testing.assert_array_equal(batch[i], rh.project_cone(x[i : i + 1], mu[i], bi[i])[0])


# ------------------------------------------------------------ law and residuals


def regime(lam_n, lam_t, gamma_n, gamma_t, mu, bi):
    return stack(lam_n, lam_t), stack(gamma_n, gamma_t), mu, bi


def solution_regimes(rng, n, s):
    """Solution pairs of (13) for every regime, as name -> (lam, gamma, mu, bi)."""
    t = s - 1
    all_families = GENERIC
    base_families = ["truncated", "cylinder"]
    out = {}

    mu, bi = parameters(rng, n, all_families)
    lam_n = rng.uniform(0.1, 2.0, n)
    lam_t = ((bi + mu * lam_n) * rng.uniform(0.0, 0.9, n))[:, None] * unit_vectors(rng, n, t)
    out["rigid_interior"] = regime(lam_n, lam_t, np.zeros(n), np.zeros((n, t)), mu, bi)

    mu, bi = parameters(rng, n, all_families)
    lam_n = rng.uniform(0.1, 2.0, n)
    e = unit_vectors(rng, n, t)
    slip = rng.uniform(0.1, 3.0, n)[:, None]
    out["sliding_conical_face"] = regime(
        lam_n, (bi + mu * lam_n)[:, None] * e, np.zeros(n), -slip * e, mu, bi
    )

    mu, bi = parameters(rng, n, all_families)
    gamma_t = np.where((bi > 0)[:, None], 0.0, rng.normal(size=(n, t)))
    out["take_off_apex"] = regime(
        np.zeros(n), np.zeros((n, t)), rng.uniform(0.1, 3.0, n), gamma_t, mu, bi
    )

    mu, bi = parameters(rng, n, base_families)
    lam_t = (bi * rng.uniform(0.0, 0.9, n))[:, None] * unit_vectors(rng, n, t)
    gamma_n = rng.uniform(0.0, 3.0, n) * (rng.random(n) > 0.2)
    out["take_off_base"] = regime(np.zeros(n), lam_t, gamma_n, np.zeros((n, t)), mu, bi)

    mu, bi = parameters(rng, n, all_families)
    e = unit_vectors(rng, n, t)
    gamma_n = rng.uniform(0.0, 3.0, n) * (rng.random(n) > 0.2)
    out["edge"] = regime(
        np.zeros(n), bi[:, None] * e, gamma_n, -rng.uniform(0.1, 3.0, n)[:, None] * e, mu, bi
    )

    mu, bi = parameters(rng, n, all_families)
    out["fixed_point"] = fixed_point_solutions(rng, n, s, mu, bi, xi=rng.uniform(0.1, 5.0, n))
    return out


def fixed_point_solutions(rng, n, s, mu, bi, xi):
    """lam = Pi_K(z), gamma_hat = (lam - z)/xi gives f_DS*(lam, gamma) = 0 for any z."""
    z = random_points(rng, n, s)
    lam = rh.project_cone(z, mu, bi)
    gamma_hat = (lam - z) / xi[:, None]
    gamma = gamma_hat.copy()
    gamma[:, 0] -= mu * norms(gamma_hat[:, 1:])  # inverse of eq. (17)
    return lam, gamma, mu, bi


def non_solution_regimes(rng, n, s):
    """Pairs violating (13) by a margin, as name -> (lam, gamma, mu, bi)."""
    t = s - 1
    positive_kappa = ["cone", "truncated", "cylinder"]
    base_families = ["truncated", "cylinder"]
    out = {}

    def sliding(families, yield_fraction=1.0):
        mu, bi = parameters(rng, n, families)
        lam_n = rng.uniform(0.1, 2.0, n)
        e = unit_vectors(rng, n, t)
        lam_t = (yield_fraction * (bi + mu * lam_n))[:, None] * e
        return mu, bi, lam_n, lam_t, e, rng.uniform(0.1, 3.0, n)[:, None]

    mu, bi = parameters(rng, n, positive_kappa)
    lam_n = rng.uniform(0.1, 2.0, n)
    lam_t = ((bi + mu * lam_n) * rng.uniform(0.0, 0.9, n))[:, None] * unit_vectors(rng, n, t)
    gamma_t = rng.uniform(0.1, 2.0, n)[:, None] * unit_vectors(rng, n, t)
    out["rigid_but_flowing"] = regime(lam_n, lam_t, np.zeros(n), gamma_t, mu, bi)
    gamma_n = rng.choice([-1.0, 1.0], n) * rng.uniform(0.1, 2.0, n)
    out["rigid_with_volume_change"] = regime(lam_n, lam_t, gamma_n, np.zeros((n, t)), mu, bi)

    mu, bi, lam_n, lam_t, e, slip = sliding(positive_kappa)
    out["sliding_wrong_direction"] = regime(lam_n, lam_t, np.zeros(n), slip * e, mu, bi)
    skew = orthogonal_unit_vectors(rng, e)
    out["sliding_not_collinear"] = regime(lam_n, lam_t, np.zeros(n), slip * (skew - e), mu, bi)
    out["sliding_dilating"] = regime(lam_n, lam_t, rng.uniform(0.1, 2.0, n), -slip * e, mu, bi)
    out["sliding_compacting"] = regime(lam_n, lam_t, -rng.uniform(0.1, 2.0, n), -slip * e, mu, bi)

    mu, bi, lam_n, lam_t, e, slip = sliding(positive_kappa, yield_fraction=0.5)
    out["sliding_below_yield"] = regime(lam_n, lam_t, np.zeros(n), -slip * e, mu, bi)

    mu, bi, lam_n, lam_t, e, slip = sliding(GENERIC)
    lam_t = lam_t + rng.uniform(0.1, 1.0, n)[:, None] * e
    out["outside_cone"] = regime(lam_n, lam_t, np.zeros(n), -slip * e, mu, bi)

    mu, bi = parameters(rng, n, GENERIC)
    lam_n = -rng.uniform(0.1, 2.0, n)
    gamma_n = rng.uniform(0.0, 2.0, n)
    out["negative_pressure"] = regime(lam_n, np.zeros((n, t)), gamma_n, np.zeros((n, t)), mu, bi)

    mu, bi = parameters(rng, n, GENERIC)
    gamma_n = -rng.uniform(0.1, 2.0, n)
    out["take_off_compacting"] = regime(
        np.zeros(n), np.zeros((n, t)), gamma_n, rng.normal(size=(n, t)), mu, bi
    )

    mu, bi = parameters(rng, n, base_families)
    lam_t = (bi * rng.uniform(0.0, 0.9, n))[:, None] * unit_vectors(rng, n, t)
    gamma_t = rng.uniform(0.1, 2.0, n)[:, None] * unit_vectors(rng, n, t)
    out["base_flowing"] = regime(np.zeros(n), lam_t, rng.uniform(0.0, 2.0, n), gamma_t, mu, bi)
    out["base_compacting"] = regime(
        np.zeros(n), lam_t, -rng.uniform(0.1, 2.0, n), np.zeros((n, t)), mu, bi
    )

    mu, bi = parameters(rng, n, base_families)
    e = unit_vectors(rng, n, t)
    slip = rng.uniform(0.1, 3.0, n)[:, None]
    out["edge_wrong_direction"] = regime(
        np.zeros(n), bi[:, None] * e, np.zeros(n), slip * e, mu, bi
    )
    out["edge_compacting"] = regime(
        np.zeros(n), bi[:, None] * e, -rng.uniform(0.1, 2.0, n), -slip * e, mu, bi
    )
    return out


SOLUTION_NAMES = [
    "rigid_interior", "sliding_conical_face", "take_off_apex", "take_off_base", "edge",
    "fixed_point",
]
NON_SOLUTION_NAMES = [
    "rigid_but_flowing", "rigid_with_volume_change", "sliding_wrong_direction",
    "sliding_not_collinear", "sliding_dilating", "sliding_compacting", "sliding_below_yield",
    "outside_cone", "negative_pressure", "take_off_compacting", "base_flowing",
    "base_compacting", "edge_wrong_direction", "edge_compacting",
]
NO_CONE_REGIMES = {"take_off_base"}  # needs Bi > 0, so Corollary 1 never applies
N_REGIME = 500


def residual_norms(lam, gamma, mu, bi):
    """Norms of every residual whose zero set is the law, name -> (n,) array."""
    out = {}
    for xi_n, xi_t in XI_PAIRS:
        out[f"f_ac({xi_n},{xi_t})"] = norms(rh.f_ac(lam, gamma, mu, bi, xi_n, xi_t))
    for xi in XIS:
        out[f"f_ds({xi})"] = norms(rh.f_ds(lam, gamma, mu, bi, xi))
    xi = np.linspace(0.2, 4.0, len(lam))
    out["f_ac(array)"] = norms(rh.f_ac(lam, gamma, mu, bi, xi, xi[::-1]))
    out["f_ds(array)"] = norms(rh.f_ds(lam, gamma, mu, bi, xi))
    return out


def fischer_burmeister_norms(lam, gamma, mu, bi):
    """FB residual norms on the points where Corollary 1 applies (Bi = 0 < mu)."""
    where = (bi == 0) & (mu > 0)
    return {
        f"fb({xi})": norms(rh.fischer_burmeister(lam[where], gamma[where], mu[where], xi))
        for xi in XIS
    }


@pytest.fixture(scope="module", params=DIMS)
def regimes(request):
    d = request.param
    s = rh.stress_size(d)
    solutions = solution_regimes(rng_for(d, 7), N_REGIME, s)
    non_solutions = non_solution_regimes(rng_for(d, 8), N_REGIME, s)
    assert sorted(solutions) == sorted(SOLUTION_NAMES)
    assert sorted(non_solutions) == sorted(NON_SOLUTION_NAMES)
    return solutions, non_solutions


@pytest.mark.parametrize("name", SOLUTION_NAMES)
def test_solutions_satisfy_every_formulation(regimes, name):
    lam, gamma, mu, bi = regimes[0][name]
    assert np.all(rh.satisfies_law(lam, gamma, mu, bi))  # (13)
    for label, r in residual_norms(lam, gamma, mu, bi).items():  # Theorems 2 and 3
        assert np.max(r, initial=0.0) <= ZERO, label
    fb = fischer_burmeister_norms(lam, gamma, mu, bi)  # Corollary 1
    assert all(r.size > 0 for r in fb.values()) or name in NO_CONE_REGIMES
    for label, r in fb.items():
        assert np.max(r, initial=0.0) <= ZERO, label


@pytest.mark.parametrize("name", SOLUTION_NAMES)
def test_corollary_1_orthogonality(regimes, name):
    lam, gamma, mu, bi = regimes[0][name]
    where = (bi == 0) & (mu > 0)
    lam, gamma, mu = lam[where], gamma[where], mu[where]
    gamma_hat = rh.de_saxce(gamma, mu)
    assert np.all(in_cone(lam, mu, 0.0, slack=1e-12))
    assert np.all(in_cone(gamma_hat, 1.0 / mu, 0.0, slack=1e-12))
    np.testing.assert_allclose(np.sum(lam * gamma_hat, axis=1), 0.0, atol=1e-12)


@pytest.mark.parametrize("name", NON_SOLUTION_NAMES)
def test_non_solutions_rejected_by_every_formulation(regimes, name):
    lam, gamma, mu, bi = regimes[1][name]
    assert not np.any(rh.satisfies_law(lam, gamma, mu, bi))
    residuals = residual_norms(lam, gamma, mu, bi)
    residuals.update(fischer_burmeister_norms(lam, gamma, mu, bi))
    for label, r in residuals.items():
        assert np.min(r, initial=np.inf) > NONZERO, label


@pytest.mark.parametrize("d", DIMS)
def test_formulations_agree_on_random_pairs(d):
    rng = rng_for(d, 9)
    s = rh.stress_size(d)
    mu, bi = parameters(rng, 2 * N_POINTS, GENERIC)
    lam, gamma = random_points(rng, 2 * N_POINTS, s), random_points(rng, 2 * N_POINTS, s)
    fp_lam, fp_gamma, _, _ = fixed_point_solutions(
        rng, N_POINTS, s, mu[:N_POINTS], bi[:N_POINTS], xi=np.ones(N_POINTS)
    )
    lam[:N_POINTS], gamma[:N_POINTS] = fp_lam, fp_gamma
    law = rh.satisfies_law(lam, gamma, mu, bi)
    ac_zero = norms(rh.f_ac(lam, gamma, mu, bi)) < ROUNDING
    ds_zero = norms(rh.f_ds(lam, gamma, mu, bi)) < ROUNDING
    np.testing.assert_array_equal(ac_zero, law)
    np.testing.assert_array_equal(ds_zero, law)
    assert np.all(law[:N_POINTS]) and not np.any(law[N_POINTS:])


# ------------------------------------------------------- compiled kernels (Bi = 0 and f_AC)


def per_point(kernel, *arrays):
    """A max-norm kernel evaluated on every point alone."""
    n = len(arrays[0])
    return np.array([kernel(*(a[i : i + 1] for a in arrays)) for i in range(n)])


def kernel_inputs(d, salt):
    """Random pairs, constructed solutions and non-solutions, per-point ξ."""
    rng = rng_for(d, salt)
    s = rh.stress_size(d)
    mu, bi = parameters(rng, N_POINTS, GENERIC)
    lam, gamma = random_points(rng, N_POINTS, s), random_points(rng, N_POINTS, s)
    pairs = [(lam, gamma, mu, bi)]
    pairs += list(solution_regimes(rng, N_REGIME, s).values())
    pairs += list(non_solution_regimes(rng, N_REGIME, s).values())
    lam, gamma, mu, bi = (np.concatenate(parts) for parts in zip(*pairs))
    zero = np.zeros((4, s))
    zero[1, 0] = zero[2, 1] = 1.0            # the apex, an axis point, a pure tangent
    lam, gamma = np.r_[lam, zero], np.r_[gamma, zero[::-1]]
    mu, bi = np.r_[mu, np.ones(4)], np.r_[bi, np.zeros(4)]
    return lam, gamma, mu, bi, rng.uniform(0.1, 7.0, len(mu))


@pytest.mark.parametrize("d", DIMS)
def test_projection_kernel_equals_projection_when_bi_is_zero(d):
    lam, _, mu, _, _ = kernel_inputs(d, 11)
    mu = np.where(mu > 0, mu, 0.5)
    z = sample_in_cone(rng_for(d, 12), N_POINTS, lam.shape[1], mu[:N_POINTS], np.zeros(N_POINTS))
    for points, m in ((lam, mu), (z, mu[:N_POINTS])):
        projected = points.copy()
        kernels.project_friction_cone(projected, m)
        np.testing.assert_allclose(projected, rh.project_cone(points, m, 0.0), rtol=1e-14, atol=1e-14)
    e = unit_vectors(rng_for(d, 13), 1, lam.shape[1] - 1)[0]
    for mu_c, bi_c, (x_n, x_t), (p_n, p_t) in HAND_CASES.values():
        if bi_c == 0:
            p = np.r_[x_n, x_t * e][None]
            kernels.project_friction_cone(p, np.array([mu_c]))
            np.testing.assert_allclose(p[0], np.r_[p_n, p_t * e], atol=1e-14)


@pytest.mark.parametrize("d", DIMS)
def test_residual_kernels_equal_rheology(d):
    lam, gamma, mu, bi, xi = kernel_inputs(d, 14)
    ac = norms(rh.f_ac(lam, gamma, mu, bi, xi_n=xi, xi_t=xi))
    np.testing.assert_allclose(per_point(kernels.alart_curnier, lam, gamma, xi, mu, bi), ac,
                               rtol=1e-12, atol=ROUNDING)
    cone = (bi == 0) & (mu > 0)
    lam, gamma, mu, xi = lam[cone], gamma[cone], mu[cone], xi[cone]
    fb = norms(rh.fischer_burmeister(lam, gamma, mu, xi))
    np.testing.assert_allclose(per_point(kernels.fischer_burmeister, lam, gamma, xi, mu), fb,
                               rtol=1e-12, atol=ROUNDING)
    step = norms(rh.project_cone(lam - xi[:, None] * gamma, mu, 0.0) - lam)
    np.testing.assert_allclose(per_point(kernels.inner_residual, lam, gamma, xi, mu), step,
                               rtol=1e-12, atol=ROUNDING)
    assert kernels.fischer_burmeister(lam, gamma, xi, mu) == pytest.approx(fb.max(), rel=1e-12)
    assert min(fb.max(), step.max()) > NONZERO           # the maximum is not trivially 0


@pytest.mark.parametrize("d", DIMS)
def test_fused_apgd_updates_equal_their_formulas(d):
    lam, gamma, mu, _, xi = kernel_inputs(d, 16)
    mu = np.where(mu > 0, mu, 0.5)
    metric = np.repeat(xi[:, None], lam.shape[1], axis=1)
    x, step = np.empty_like(lam), np.empty_like(lam)
    kernels.projected_step(0.7, lam, gamma, metric, mu, x, step)
    np.testing.assert_allclose(x, rh.project_cone(lam - 0.7 * metric * gamma, mu, 0.0), rtol=1e-14, atol=1e-14)
    np.testing.assert_array_equal(step, x - lam)
    flat = [a.ravel().copy() for a in (lam, gamma, x, metric, step)]
    y, Wy, gy = (np.empty_like(flat[0]) for _ in range(3))
    kernels.extrapolate(0.3, *flat, y, Wy, gy)
    np.testing.assert_array_equal(y, flat[0] + 0.3 * (flat[0] - flat[1]))
    np.testing.assert_array_equal(Wy, flat[2] + 0.3 * (flat[2] - flat[3]))
    np.testing.assert_array_equal(gy, Wy + flat[4])


@pytest.mark.parametrize("where", [0, 7, -1])
def test_residual_kernels_keep_a_nan(where):
    lam, gamma, mu, bi, xi = kernel_inputs(2, 15)
    lam[where, 1] = np.nan
    assert np.isnan(kernels.alart_curnier(lam, gamma, xi, mu, bi))
    assert np.isnan(kernels.inner_residual(lam, gamma, xi, mu))
    assert np.isnan(kernels.fischer_burmeister(lam, gamma, xi, np.where(mu > 0, mu, 1.0)))


def test_residual_kernels_of_no_points_are_zero():
    empty, none = np.zeros((0, 3)), np.zeros(0)
    assert kernels.alart_curnier(empty, empty, none, none, none) == 0.0
    assert kernels.inner_residual(empty, empty, none, none) == 0.0
    assert kernels.fischer_burmeister(empty, empty, none, none) == 0.0


# ------------------------------------------------------------------ misc and API


def test_de_saxce_eq_17():
    gamma = np.array([[1.0, 3.0, 4.0], [-2.0, 0.0, 0.0]])
    np.testing.assert_allclose(rh.de_saxce(gamma, 0.5), [[3.5, 3.0, 4.0], [-2.0, 0.0, 0.0]])


def test_inputs_not_modified():
    rng = np.random.default_rng(10)
    lam, gamma = rng.normal(size=(2, 50, 6))
    mu, bi = rng.uniform(0.1, 1.0, (2, 50))
    copies = [a.copy() for a in (lam, gamma, mu, bi)]
    rh.project_cone(lam, mu, bi)
    rh.de_saxce(gamma, mu)
    rh.f_ac(lam, gamma, mu, bi, 2.0, 3.0)
    rh.f_ds(lam, gamma, mu, bi, 2.0)
    rh.fischer_burmeister(lam, gamma, mu, 2.0)
    rh.satisfies_law(lam, gamma, mu, bi)
    for a, b in zip((lam, gamma, mu, bi), copies):
        np.testing.assert_array_equal(a, b)


def test_zero_tangential_parts_are_finite():
    lam = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    gamma = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    for mu, bi in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)]:
        for f in (rh.f_ac, rh.f_ds):
            assert np.all(np.isfinite(f(lam, gamma, mu, bi)))
        assert np.all(np.isfinite(rh.project_cone(lam, mu, bi)))
        assert np.all(rh.satisfies_law(lam[:2], gamma[:2], mu, bi))
    assert np.all(np.isfinite(rh.fischer_burmeister(lam, gamma, 1.0)))
    assert np.all(norms(rh.fischer_burmeister(lam[:2], gamma[:2], 1.0)) == 0.0)


def call_with(function, mu, bi):
    x = np.ones((4, 3))
    calls = {
        "project_cone": lambda: rh.project_cone(x, mu, bi),
        "de_saxce": lambda: rh.de_saxce(x, mu),
        "f_ac": lambda: rh.f_ac(x, x, mu, bi),
        "f_ds": lambda: rh.f_ds(x, x, mu, bi),
        "satisfies_law": lambda: rh.satisfies_law(x, x, mu, bi),
    }
    return calls[function]()


@pytest.mark.parametrize("function", ["project_cone", "de_saxce", "f_ac", "f_ds", "satisfies_law"])
def test_negative_mu_raises(function):
    with pytest.raises(ValueError, match="friction coefficient mu must be non-negative, got -0.1"):
        call_with(function, -0.1, 0.0)
    with pytest.raises(ValueError, match="mu must be non-negative"):
        call_with(function, np.array([0.5, 0.0, -0.3, 1.0]), 0.0)


@pytest.mark.parametrize("function", ["project_cone", "f_ac", "f_ds", "satisfies_law"])
def test_negative_bi_raises(function):
    with pytest.raises(ValueError, match="bi must be non-negative, got -0.2"):
        call_with(function, 0.5, -0.2)
    with pytest.raises(ValueError, match="bi must be non-negative"):
        call_with(function, 0.5, np.array([0.5, 0.0, -0.3, 1.0]))


def test_fischer_burmeister_requires_positive_mu():
    x = np.ones((3, 3))
    with pytest.raises(ValueError, match="mu must be positive"):
        rh.fischer_burmeister(x, x, 0.0)
    with pytest.raises(ValueError, match="mu must be positive"):
        rh.fischer_burmeister(x, x, np.array([1.0, 0.0, 2.0]))


def test_non_positive_steps_raise():
    x = np.ones((3, 3))
    with pytest.raises(ValueError, match="xi"):
        rh.f_ds(x, x, 1.0, 0.0, xi=0.0)
    with pytest.raises(ValueError, match="xi_t"):
        rh.f_ac(x, x, 1.0, 0.0, xi_t=-1.0)


@pytest.mark.parametrize("d", DIMS)
def test_shift_kernel_is_the_de_saxce_change_of_variable(d):
    """(μ‖γ_T‖; 0) = γ̂ − γ (eq. 17), on points of every regime."""
    _, gamma, mu, _, _ = kernel_inputs(d, 15)
    out = np.full_like(gamma, np.nan)
    kernels.de_saxce_shift(gamma, mu, out)
    np.testing.assert_allclose(out, rh.de_saxce(gamma, mu) - gamma, rtol=1e-14, atol=1e-14)
