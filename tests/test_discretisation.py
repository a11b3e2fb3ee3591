"""The discrete creeping problem (35) of §4.3, checked against facts that do
not depend on how it is assembled: A is SPD once the walls hold the
velocity, H u is the weighted strain rate 2 w_q χ⁻¹(D(u)(x_q)) for a linear
velocity (DESIGN.md), the constraint weights integrate 1, the load
integrates gravity, and Dirichlet dofs are the ones on the named boundary.
"""
import numpy as np
import pytest
import scipy.sparse.linalg as spla
from skfem import Basis, ElementTriP1, condense, solve
from skfem.assembly import BilinearForm
from skfem.helpers import ddot, div, dot, sym_grad

from petgran.fem import assembly as fem
from petgran.fem.dirichlet import eliminate_dirichlet
from petgran.fem.elements import ELEMENT_PAIRS
from petgran.fem.postprocess import vertex_velocity
from petgran import meshes
from petgran.errors import InputError
from petgran.rheology.drucker_prager import chi_inv

PAIRS = sorted(ELEMENT_PAIRS)
CONTINUOUS = [name for name in PAIRS if not ELEMENT_PAIRS[name].discontinuous]
DISCONTINUOUS = [name for name in PAIRS if ELEMENT_PAIRS[name].discontinuous]
X, Y = (-1.0, 0.0), (-1.0, 1.0)
AREA = (X[1] - X[0]) * (Y[1] - Y[0])
WALLS = {"bottom": {"ux": 0.0, "uy": 0.0}, "top": {"ux": 0.0, "uy": 0.0},
         "left": {"uy": 0.0}, "right": {"uy": 0.0}}
# an arbitrary velocity gradient: shear, stretch and rotation all present
G = np.array([[0.3, -1.7], [0.9, 0.55]])
EXACT = 1e-11   # assembled quantities that are exact up to rounding


def tiny_mesh(jitter=0.0, h=0.25):
    return meshes.rectangle(x=X, y=Y, h=h, jitter=jitter, seed=3)


def linear_velocity(basis, gradient):
    """Dof vector of u(x) = G x interpolated at the Lagrange nodes; dof i
    carries component i mod 2 (dofs interleaved by node)."""
    values = gradient @ basis.doflocs                 # (2, n_dofs): u at each dof location
    component = np.arange(basis.N) % 2
    return values[component, np.arange(basis.N)]


def test_pairs_are_the_papers():
    """§6.1.2 compares exactly these five pairs."""
    assert set(ELEMENT_PAIRS) == {"P1-P1", "P2-P1", "P2-P1d", "P3-P2d", "P4-P1d"}
    assert set(CONTINUOUS) == {"P1-P1", "P2-P1"}


@pytest.mark.parametrize("element", PAIRS)
def test_linear_velocity_interpolation_is_exact(element):
    """The dof vector of G x reproduces G x at every quadrature point (so
    the numbering assumption of linear_velocity is right)."""
    disc = fem.discretise(tiny_mesh(jitter=0.2), element, re=1.0)
    uh = np.asarray(disc.basis.interpolate(linear_velocity(disc.basis, G)))
    x = np.asarray(disc.basis.global_coordinates())
    np.testing.assert_allclose(uh, np.einsum("ij,j...->i...", G, x), atol=EXACT)


@pytest.mark.parametrize("element", PAIRS)
def test_viscous_matrix_is_spd_after_dirichlet_elimination(element):
    disc = fem.discretise(tiny_mesh(), element, re=2.0, bulk=0.5, boundaries=WALLS)
    A, _, _, _ = eliminate_dirichlet(disc)
    dense = A.toarray()
    assert np.abs(dense - dense.T).max() <= EXACT * np.abs(dense).max()
    eigenvalues = np.linalg.eigvalsh(dense)
    assert eigenvalues.min() > 1e-8 * eigenvalues.max()


@pytest.mark.parametrize("element", PAIRS)
def test_viscous_matrix_without_walls_has_the_rigid_motions_as_kernel(element):
    """Without Dirichlet data A is only semi-definite: translations and the
    rotation have zero viscous dissipation (D(u) = 0), and nothing else does."""
    disc = fem.discretise(tiny_mesh(), element, re=1.0)
    eigenvalues = np.linalg.eigvalsh(disc.A.toarray())
    scale = eigenvalues.max()
    assert np.sum(eigenvalues < 1e-10 * scale) == 3
    assert eigenvalues.min() > -1e-10 * scale
    rotation = linear_velocity(disc.basis, np.array([[0.0, -1.0], [1.0, 0.0]]))
    assert np.abs(disc.A @ rotation).max() < 1e-10 * scale


@pytest.mark.parametrize("element", PAIRS)
def test_eliminated_system_is_the_dirichlet_problem(element):
    """A⁻¹ l after elimination is the Stokes-like solution with the boundary
    values in place (λ = 0), the same as scikit-fem's own condensation."""
    boundaries = {"bottom": {"ux": 0.0, "uy": 0.0}, "top": {"ux": 0.75, "uy": 0.0},
                  "left": {"uy": 0.0}, "right": {"uy": 0.0}}
    disc = fem.discretise(tiny_mesh(), element, re=1.0, gravity=(1.0, 0.0), boundaries=boundaries)
    A, H, l, k = eliminate_dirichlet(disc)
    u = spla.spsolve(A.tocsc(), l)
    expected = np.zeros(disc.basis.N)
    expected[disc.dirichlet_dofs] = disc.dirichlet_values
    expected = solve(*condense(disc.A, disc.l, x=expected, D=disc.dirichlet_dofs))
    np.testing.assert_allclose(u, expected, atol=1e-10)
    np.testing.assert_allclose(u[disc.dirichlet_dofs], disc.dirichlet_values, atol=EXACT)
    # H lost its Dirichlet columns; their strain rate is in k
    np.testing.assert_allclose(H @ u + k, disc.H @ u, atol=1e-10)


@pytest.mark.parametrize("element", DISCONTINUOUS)
@pytest.mark.parametrize("jitter", [0.0, 0.2])
def test_H_of_linear_velocity_is_weighted_strain_rate_discontinuous(element, jitter):
    """(H u)_q = 2 w_q χ⁻¹(sym G) at every Gauss point, w_q the Gauss weight."""
    disc = fem.discretise(tiny_mesh(jitter), element, re=1.0)
    gamma = (disc.H @ linear_velocity(disc.basis, G)).reshape(disc.n_points, disc.stress_size)
    expected = 2.0 * disc.point_weights[:, None] * chi_inv(0.5 * (G + G.T))[None, :]
    np.testing.assert_allclose(gamma, expected, rtol=0, atol=EXACT)


@pytest.mark.parametrize("element", DISCONTINUOUS)
@pytest.mark.parametrize("jitter", [0.0, 0.2])
def test_discontinuous_points_are_a_gauss_rule_per_element(element, jitter):
    """The weights of each element's points add up to its area, and the
    points lie inside their element."""
    mesh = tiny_mesh(jitter)
    disc = fem.discretise(mesh, element, re=1.0)
    areas = Basis(mesh, ElementTriP1()).dx.sum(axis=1)
    per_element = np.bincount(disc.point_elements, disc.point_weights, minlength=len(areas))
    np.testing.assert_allclose(per_element, areas, rtol=1e-12)
    corners = mesh.p[:, mesh.t[:, disc.point_elements]]          # (2, 3, n_Q)
    a, b, c = (corners[:, i] for i in range(3))
    x = disc.point_coords.T

    def cross(u, v):
        return u[0] * v[1] - u[1] * v[0]

    total = cross(b - a, c - a)
    barycentric = np.array([cross(b - x, c - x), cross(c - x, a - x), cross(a - x, b - x)]) / total
    assert barycentric.min() > 0.0


@pytest.mark.parametrize("element", CONTINUOUS)
@pytest.mark.parametrize("jitter", [0.0, 0.2])
def test_H_of_linear_velocity_is_weighted_strain_rate_continuous(element, jitter):
    """Continuous P1 stresses (§4.3.5): one point per vertex with the lumped
    (trapezoidal) weight ∫ φ_k, and its row block is 2 ∫φ_k χ⁻¹(sym G)."""
    mesh = tiny_mesh(jitter)
    disc = fem.discretise(mesh, element, re=1.0)
    assert disc.n_points == mesh.p.shape[1]
    np.testing.assert_allclose(disc.point_coords, mesh.p.T, atol=0)
    p1 = Basis(mesh, ElementTriP1())

    @BilinearForm
    def mass(u, v, w):
        return u * v

    lumped = np.asarray(mass.assemble(p1).sum(axis=1)).ravel()
    np.testing.assert_allclose(disc.point_weights, lumped, rtol=1e-12)
    gamma = (disc.H @ linear_velocity(disc.basis, G)).reshape(disc.n_points, disc.stress_size)
    expected = 2.0 * lumped[:, None] * chi_inv(0.5 * (G + G.T))[None, :]
    np.testing.assert_allclose(gamma, expected, rtol=0, atol=EXACT)


@pytest.mark.parametrize("element", PAIRS)
def test_H_sees_no_strain_in_rigid_motions(element):
    disc = fem.discretise(tiny_mesh(0.2), element, re=1.0)
    rigid = linear_velocity(disc.basis, np.array([[0.0, -2.0], [2.0, 0.0]])) + np.tile([0.4, -1.1], disc.basis.N // 2)
    assert np.abs(disc.H @ rigid).max() < EXACT


@pytest.mark.parametrize("element", PAIRS)
def test_point_weights_sum_to_domain_area(element):
    disc = fem.discretise(tiny_mesh(0.2), element, re=1.0)
    assert disc.point_weights.min() > 0
    assert disc.point_weights.sum() == pytest.approx(AREA, rel=1e-12)


@pytest.mark.parametrize("element", PAIRS)
def test_gravity_load_integrates_to_area(element):
    """Σ_i l_i over the x dofs is ∫ e_g · e_x = area (partition of unity)."""
    disc = fem.discretise(tiny_mesh(0.2), element, re=1.0, gravity=(1.0, 0.0))
    assert disc.l[0::2].sum() == pytest.approx(AREA, rel=1e-12)
    assert abs(disc.l[1::2].sum()) < EXACT
    tilted = fem.discretise(tiny_mesh(0.2), element, re=1.0, gravity=(0.6, -0.8))
    assert tilted.l[0::2].sum() == pytest.approx(0.6 * AREA, rel=1e-12)
    assert tilted.l[1::2].sum() == pytest.approx(-0.8 * AREA, rel=1e-12)


@pytest.mark.parametrize("element", PAIRS)
def test_dirichlet_dofs_are_those_of_the_named_boundary(element):
    """ux and uy on ``bottom`` (y = -1), uy only on ``left`` (x = -1)."""
    boundaries = {"bottom": {"ux": 0.25, "uy": -0.5}, "left": {"uy": 2.0}}
    disc = fem.discretise(tiny_mesh(0.2), element, re=1.0, boundaries=boundaries)
    locs = disc.basis.doflocs
    component = np.arange(disc.basis.N) % 2
    on_bottom = np.abs(locs[1] - Y[0]) < 1e-12
    on_left = np.abs(locs[0] - X[0]) < 1e-12
    expected = np.flatnonzero(on_bottom | (on_left & (component == 1)))
    np.testing.assert_array_equal(np.sort(disc.dirichlet_dofs), expected)
    values = dict(zip(disc.dirichlet_dofs, disc.dirichlet_values))
    for dof in expected:
        if on_bottom[dof]:
            assert values[dof] == (0.25 if component[dof] == 0 else -0.5)
        else:
            assert values[dof] == 2.0
    # P_k has k + 1 nodes per edge: the bottom edge (length 1) has 4 edges at h = 1/4
    k = disc.pair.velocity_order
    assert on_bottom.sum() == 2 * (4 * k + 1)


@pytest.mark.parametrize("element", PAIRS)
def test_traction_free_case_has_no_dirichlet_dofs(element):
    disc = fem.discretise(tiny_mesh(), element, re=1.0)
    assert len(disc.dirichlet_dofs) == 0


def test_unknown_boundary_name_is_an_input_error():
    with pytest.raises(InputError, match="'inlet'") as info:
        fem.discretise(tiny_mesh(), "P2-P1d", re=1.0, boundaries={"inlet": {"ux": 0.0}})
    # the message also tells which boundaries the mesh has
    for name in ("bottom", "left", "right", "top"):
        assert name in str(info.value)


def test_unknown_element_pair_is_an_input_error():
    with pytest.raises(InputError, match="P5-P1d"):
        fem.discretise(tiny_mesh(), "P5-P1d", re=1.0)


@pytest.mark.parametrize("re, bulk", [(0.0, 1.0), (-1.0, 1.0), (1.0, -0.5)])
def test_bad_material_parameters_are_input_errors(re, bulk):
    with pytest.raises(InputError):
        fem.discretise(tiny_mesh(), "P2-P1d", re=re, bulk=bulk)


def test_boundary_pressure_pushes_inward():
    """A pressure p on ``right`` (outward normal +x) is the force −p n:
    Σ l_x = −p · |right| with gravity off."""
    disc = fem.discretise(tiny_mesh(0.2), "P2-P1d", re=1.0, gravity=(0.0, 0.0),
                          boundaries={"right": {"pressure": 0.7}})
    assert disc.l[0::2].sum() == pytest.approx(-0.7 * (Y[1] - Y[0]), rel=1e-12)
    assert abs(disc.l[1::2].sum()) < EXACT


def test_vertex_velocity_of_linear_field():
    disc = fem.discretise(tiny_mesh(0.2), "P2-P1d", re=1.0)
    u = linear_velocity(disc.basis, G)
    np.testing.assert_allclose(vertex_velocity(disc, u), (G @ disc.mesh.p).T, atol=EXACT)


@pytest.mark.parametrize("element", PAIRS)
def test_viscous_matrix_is_scikit_fems_bilinear_form(element):
    """discretise assembles a(u, v) + M/Δt (Prop. 1, §5.2) element by element
    itself (for speed); scikit-fem's BilinearForm of the same form agrees."""
    re, bulk, inverse_dt = 0.5, 0.3, 2.0
    disc = fem.discretise(tiny_mesh(0.2), element, re=re, bulk=bulk, inverse_dt=inverse_dt)

    @BilinearForm
    def viscous(u, v, w):
        return (2.0 / re * (ddot(sym_grad(u), sym_grad(v)) + (bulk - 1.0) / 2 * div(u) * div(v))
                + inverse_dt * dot(u, v))

    reference = viscous.assemble(disc.basis).toarray()
    np.testing.assert_allclose(disc.A.toarray(), reference, atol=EXACT * abs(reference).max())


def test_mass_term_of_inertia_adds_m_over_dt():
    """inverse_dt adds M/Δt to A (§5.2): uᵀ(A_dt − A)u = ∫|u|²/Δt."""
    mesh = tiny_mesh(0.2)
    plain = fem.discretise(mesh, "P2-P1d", re=1.0)
    inertial = fem.discretise(mesh, "P2-P1d", re=1.0, inverse_dt=4.0)
    u = np.tile([1.0, 0.0], plain.basis.N // 2)      # uniform e_x
    assert u @ (inertial.A - plain.A) @ u == pytest.approx(4.0 * AREA, rel=1e-12)

    @BilinearForm
    def mass(a, b, w):
        return dot(a, b)

    np.testing.assert_allclose((inertial.A - plain.A).toarray(), 4.0 * mass.assemble(plain.basis).toarray(),
                               atol=1e-12)
