"""The characteristics scheme of §5.2 (petgran/fem/characteristics.py): the
advected load (1/Δt) ∫ (u∘X)·v is exact for fields P2 represents, the feet
are found in the right element (on edges and vertices too, from any start),
and feet outside the domain take the velocity of the closest boundary point."""
import numpy as np
import pytest
from skfem import Basis, BilinearForm, ElementTriP2, ElementVector, LinearForm, MeshTri
from skfem.helpers import dot

from petgran.errors import InputError
from petgran.fem import characteristics
from petgran.fem.characteristics import Characteristics

RNG = np.random.default_rng(7)


def jittered_rectangle(nx, ny, lx=1.0, ly=1.0, x0=0.0, y0=0.0, jitter=0.15):
    """A tensor mesh of the rectangle with interior vertices moved by up to jitter·h."""
    mesh = MeshTri.init_tensor(np.linspace(x0, x0 + lx, nx + 1), np.linspace(y0, y0 + ly, ny + 1))
    p = mesh.p.copy()
    interior = np.setdiff1d(np.arange(p.shape[1]), mesh.boundary_nodes())
    p[:, interior] += jitter * min(lx / nx, ly / ny) * RNG.uniform(-1, 1, (2, interior.size))
    return MeshTri(p, mesh.t)


def graded_rectangle():
    """Thin elements: x spacing from 1e-3 to 0.46, y spacing 1/3 (aspect ratio up to ~330)."""
    return MeshTri.init_tensor(np.concatenate([[0.0], np.geomspace(1e-3, 1.0, 12)]), np.linspace(0, 1, 4))


def velocity_basis(mesh):
    return Basis(mesh, ElementVector(ElementTriP2()), intorder=4)


def interpolant(basis, field):
    """Dof vector of the Lagrange interpolant of field: (2, n) points -> (2, n) values."""
    values = field(basis.doflocs)
    u = np.empty(basis.N)
    for component, dofs in enumerate(basis.split_indices()):
        u[dofs] = values[component, dofs]
    return u


def load_of(basis, values, dt):
    """(1/Δt) ∫ w·v with w given at the quadrature points (2, n_el, n_qp)."""
    return LinearForm(lambda v, w: dot(w.exact, v)).assemble(basis, exact=values) / dt


def contains(mesh, points, element, tol=1e-10):
    """Whether each point lies in its element (barycentric coordinates ≥ −tol), computed from mesh.p."""
    a, b, c = (mesh.p[:, mesh.t[j, element]] for j in range(3))
    area = np.cross((b - a).T, (c - a).T)
    lam = np.array([np.cross((c - b).T, (points - b).T), np.cross((a - c).T, (points - c).T),
                    np.cross((b - a).T, (points - a).T)]) / area
    return lam.min(axis=0) >= -tol


def test_a_constant_velocity_is_advected_unchanged():
    basis = velocity_basis(jittered_rectangle(8, 4, lx=2.0))
    c, dt = np.array([0.7, -0.3]), 0.1
    u = interpolant(basis, lambda x: c[:, None] + 0 * x)
    scheme = Characteristics(basis)
    feet = scheme.foot_points(u, dt)
    assert feet.shape == (2, basis.mesh.t.shape[1], basis.X.shape[1])     # (d, n_el, n_qp)
    assert (scheme.locate(feet)[0] < 0).any()          # some feet leave: the boundary rule keeps c too
    M = BilinearForm(lambda u, v, w: dot(u, v)).assemble(basis)       # ∫ u·v
    assert np.allclose(scheme.load(u, dt), M @ u / dt, rtol=0, atol=1e-12)
    ex = interpolant(basis, lambda x: np.array([1.0 + 0 * x[0], 0 * x[0]]))
    assert ex @ M @ ex == pytest.approx(2.0, rel=1e-12)     # ∫ e_x·e_x = area


def test_a_linear_field_is_evaluated_exactly_at_the_feet():
    B, dt = np.array([[0.5, 0.1], [-0.1, 0.4]]), 0.5
    basis = velocity_basis(jittered_rectangle(6, 6, lx=2.0, ly=2.0, x0=-1.0, y0=-1.0))
    u = interpolant(basis, lambda x: np.einsum("ij,j...->i...", B, x))
    scheme = Characteristics(basis)
    x = np.array(basis.global_coordinates())
    feet = x - dt * np.einsum("ij,j...->i...", B, x)       # (I − Δt B) x: inside the square
    assert np.allclose(scheme.foot_points(u, dt), feet, rtol=0, atol=1e-13)
    assert (scheme.locate(feet)[0] >= 0).all()
    exact = load_of(basis, np.einsum("ij,j...->i...", B, feet), dt)
    assert np.allclose(scheme.load(u, dt), exact, rtol=0, atol=1e-12 * np.abs(exact).max())


@pytest.mark.parametrize("mesh", [jittered_rectangle(10, 7), graded_rectangle()], ids=["jittered", "graded"])
@pytest.mark.parametrize("walk", [True, False], ids=["walk", "search"])
def test_points_are_found_in_their_element(mesh, walk, monkeypatch):
    if not walk:
        monkeypatch.setattr(characteristics, "MAX_WALK", 0)   # the nearest-centroid search alone
    basis = velocity_basis(mesh)
    scheme = Characteristics(basis)
    edge_midpoints = mesh.p[:, mesh.facets].mean(axis=1)
    points = np.hstack([RNG.random((2, 2000)), mesh.p, edge_midpoints])
    for start in (None, RNG.integers(0, mesh.t.shape[1], points.shape[1])):
        element, ref = scheme.locate(points, start)
        assert (element >= 0).all()
        assert contains(mesh, points, element).all()
        assert (ref >= -1e-10).all() and (ref.sum(axis=0) <= 1 + 1e-10).all()
        assert np.allclose(basis.mapping.F(ref[:, :, None], tind=element)[:, :, 0], points, rtol=0, atol=1e-14)
    outside = np.array([[1.5, -0.01, 0.5, 0.5], [0.5, 0.3, 1 + 1e-6, -3.0]])
    element, ref = scheme.locate(outside)
    assert (element == -1).all() and np.isnan(ref).all()


def test_points_outside_a_non_convex_domain_take_the_closest_boundary_point():
    mesh = MeshTri.init_lshaped().refined(3)      # [-1, 1]² without the quarter (0, 1]²
    basis = velocity_basis(mesh)
    scheme = Characteristics(basis)
    points = np.array([[0.6, 0.3, 3.0, 3.0, 0.5, -2.0, 0.2], [0.3, 0.6, 0.2, -0.2, 1.5, -2.0, 0.1]])
    closest = np.array([[0.6, 0.0, 1.0, 1.0, 0.0, -1.0, 0.2], [0.0, 0.6, 0.0, -0.2, 1.0, -1.0, 0.0]])
    assert (scheme.locate(points)[0] < 0).all()
    assert np.allclose(scheme.project(points)[0], closest, rtol=0, atol=1e-14)

    def field(x):
        return np.array([1 + x[0] - 2 * x[1], x[0] * x[1]])
    u = interpolant(basis, field)
    assert np.allclose(scheme.velocity(u, points), field(closest), rtol=0, atol=1e-13)


def test_the_closest_point_is_found_among_facets_of_very_different_lengths():
    scheme = Characteristics(velocity_basis(graded_rectangle()))
    # Seven midpoints of tiny bottom facets are nearer than that of the left
    # facet [0, 1/3] holding the closest point.
    closest, _, _ = scheme.project(np.array([[-0.1], [0.05]]))
    assert np.allclose(closest[:, 0], [0.0, 0.05], rtol=0, atol=1e-15)


def test_the_walk_reaches_nearby_feet_without_the_search(monkeypatch):
    searched = []
    search = Characteristics._search

    def counted(self, x, todo, element, ref):
        searched.append(todo.size)
        search(self, x, todo, element, ref)
    monkeypatch.setattr(Characteristics, "_search", counted)
    basis = velocity_basis(jittered_rectangle(12, 12, lx=2.0, ly=2.0, x0=-1.0, y0=-1.0))
    u = interpolant(basis, lambda x: np.array([x[0] - x[1], x[0] + x[1]]))    # |u| ≤ 2√2: feet inside
    Characteristics(basis).load(u, 0.05)                                    # moves up to ~0.8 h
    assert sum(searched) == 0


def test_feet_leaving_through_the_top_take_the_velocity_of_the_nearest_top_point():
    basis = velocity_basis(jittered_rectangle(8, 8))

    def field(x):               # down, faster to the right, and a drift to the right
        return np.array([0.3 + 0 * x[0], -(1 + x[0])])
    u, dt = interpolant(basis, field), 0.05
    scheme = Characteristics(basis)
    feet = scheme.foot_points(u, dt)
    assert (feet[1] > 1).sum() > 20 and (feet[0] < 0).any()
    closest = np.clip(feet, 0, 1)          # the closest point of the unit square
    expected = field(closest)
    assert not np.allclose(expected, field(np.array(basis.global_coordinates())))
    assert np.allclose(scheme.velocity(u, feet).reshape(feet.shape), expected, rtol=0, atol=1e-13)
    assert np.allclose(scheme.load(u, dt), load_of(basis, expected, dt), rtol=0, atol=1e-12)


def test_bad_time_steps_velocities_and_bases_are_refused():
    basis = velocity_basis(jittered_rectangle(2, 2))
    scheme, u = Characteristics(basis), np.zeros(basis.N)
    for dt in (0.0, -0.1, np.nan, np.inf, "0.1"):
        with pytest.raises(ValueError, match="time step .* must be a positive number"):
            scheme.load(u, dt)
    for wrong in (np.zeros(basis.N - 1), np.zeros((basis.N, 1))):
        with pytest.raises(InputError, match=f"the velocity has shape .* {basis.N} dofs"):
            scheme.load(wrong, 0.1)
    with pytest.raises(InputError, match="non-finite"):
        scheme.load(np.full(basis.N, np.nan), 0.1)
    with pytest.raises(InputError, match="vector Lagrange velocity basis"):
        Characteristics(Basis(basis.mesh, ElementTriP2()))
