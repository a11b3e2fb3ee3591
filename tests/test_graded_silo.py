"""The graded half-silo (gmsh): boundaries, area, local sizes, determinism, inputs."""
import numpy as np
import pytest
from skfem import Basis, ElementTriP3, Functional

from petgran.errors import InputError
from petgran.meshes.graded_silo import graded_silo

WIDTH, HEIGHT = 8.0, 8.0
# (outlet, extension): extended below as in App. B, or the opening in the floor itself
SILOS = ((0.5, 0.5), (2.0, 0.5), (0.5, 0.0))
H_MAX = 0.5


@pytest.fixture(scope="module", params=SILOS, ids=lambda s: f"D{s[0]:g}-extension{s[1]:g}")
def silo(request):
    pytest.importorskip("gmsh")
    outlet, extension = request.param
    return outlet, extension, graded_silo(WIDTH, HEIGHT, outlet, extension, h_min=outlet / 10, h_max=H_MAX)


@pytest.fixture
def case(silo):
    return silo[0], silo[2]


def _signed_areas(mesh):
    p, t = mesh.p, mesh.t
    e1, e2 = p[:, t[1]] - p[:, t[0]], p[:, t[2]] - p[:, t[0]]
    return 0.5 * (e1[0] * e2[1] - e1[1] * e2[0])


def test_named_boundaries_cover_the_boundary_once(silo):
    outlet, extension, mesh = silo
    assert set(mesh.boundaries) == {"axis", "wall", "top", "outlet"}
    named = np.concatenate(list(mesh.boundaries.values()))
    assert np.array_equal(np.sort(named), np.sort(mesh.boundary_facets()))
    # each named set is where the uniform silo puts it
    x, y = mesh.p[:, mesh.facets].mean(axis=1)
    tol, half = 1e-12, outlet / 2
    where = {
        "axis": np.abs(x) < tol,
        "wall": ((np.abs(y) < tol) & (x > half)) | (np.abs(x - WIDTH) < tol),
        "top": np.abs(y - HEIGHT) < tol,
        "outlet": ((np.abs(y + extension) < tol) & (x < half)) | ((np.abs(x - half) < tol) & (y < 0)),
    }
    for name, facets in mesh.boundaries.items():
        assert where[name][facets].all(), name


def test_area_and_vertices(silo):
    outlet, extension, mesh = silo
    areas = _signed_areas(mesh)
    exact = WIDTH * HEIGHT + outlet / 2 * extension
    assert abs(np.abs(areas).sum() - exact) <= 1e-12 * exact
    assert np.abs(areas).min() > 0.1 * (outlet / 10) ** 2
    assert np.array_equal(np.unique(mesh.t), np.arange(mesh.nvertices))       # no orphan
    assert len(np.unique(mesh.p.T, axis=0)) == mesh.nvertices                  # no duplicate
    assert (np.diff(mesh.t, axis=0) > 0).all()                                 # skfem's sorted triangles


def test_p3_interpolates_a_cubic_exactly(case):
    # sorted triangles: the two dofs of an edge agree between its neighbours
    _, mesh = case
    basis = Basis(mesh, ElementTriP3())

    def cubic(x):
        return x[0] ** 3 - 2 * x[0] * x[1] ** 2 + x[1] ** 3

    u = basis.interpolate(cubic(basis.doflocs))
    error = Functional(lambda w: (w["u"] - cubic(w.x)) ** 2).assemble(basis, u=u)
    assert np.sqrt(error) < 1e-10


def test_size_graded_from_the_outlet(case):
    outlet, mesh = case
    h_min, grading, radius = outlet / 10, 0.2, outlet
    ends = mesh.p[:, mesh.facets]
    length = np.linalg.norm(ends[:, 1] - ends[:, 0], axis=0)
    x, y = ends.mean(axis=1)
    distance = np.hypot(np.maximum(x - outlet / 2, 0), np.maximum(y, 0))
    near = distance <= radius
    far = distance >= radius + (H_MAX - h_min) / grading + H_MAX
    assert near.sum() > 100 and far.sum() > 100
    assert length[near].max() <= 1.5 * h_min
    assert length[far].min() >= 0.5 * H_MAX


def test_reproducible_and_caller_session_kept():
    gmsh = pytest.importorskip("gmsh")
    first = graded_silo(outlet=0.5, h_max=H_MAX)
    gmsh.initialize(readConfigFiles=False, interruptible=False)
    try:
        gmsh.model.add("caller")
        second = graded_silo(outlet=0.5, h_max=H_MAX)
        assert gmsh.model.getCurrent() == "caller"
    finally:
        gmsh.finalize()
    assert np.array_equal(first.p, second.p) and np.array_equal(first.t, second.t)
    assert first.boundaries.keys() == second.boundaries.keys()
    for name in first.boundaries:
        assert np.array_equal(first.boundaries[name], second.boundaries[name])


@pytest.mark.parametrize("arguments", [
    {"outlet": 16.0},
    {"outlet": -1.0},
    {"outlet": 2.0, "h_min": 0.6, "h_max": 0.5},
    {"h_min": 0.0},
    {"h_max": -0.5},
    {"outlet": 0.5, "h_min": 0.4},
    {"h_max": 9.0},
    {"extension": -0.1},
    {"grading": 0.0},
    {"radius": -1.0},
    {"width": float("nan")},
    {"height": "8"},
    {"outlet": True},
])
def test_bad_input_raises_a_one_line_input_error(arguments):
    with pytest.raises(InputError) as error:
        graded_silo(**arguments)
    assert "\n" not in str(error.value)
