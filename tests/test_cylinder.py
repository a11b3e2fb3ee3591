"""Flow past a cylinder (§6.3) on a coarse mesh: the drag two ways, the
momentum balance of the whole domain, the zero-pressure wake, the fastest
flow of the sweep (p_ext = 0) and a jammed channel, and [report]'s inputs."""
import numpy as np
import pytest

from conftest import CASES
from petgran.errors import InputError
from petgran.fem import postprocess
from petgran.io import case as case_io
from petgran.problems.creeping import solve_creeping

pytest.importorskip("gmsh")
CYLINDER = CASES / "cylinder.toml"
COARSE = ["mesh.h_max=0.1", "mesh.h_min=0.0125"]


def cylinder(*overrides):
    return case_io.load(CYLINDER, [*COARSE, *overrides])


@pytest.fixture(scope="module")
def fastest():
    """p_ext = 0, the fastest flow of the sweep, at the case's FB < 1e-3."""
    from petsc4py import PETSc
    database = PETSc.Options()
    database["petgran_tol"] = 1e-3
    try:
        case = cylinder("boundary.outlet.pressure=0.0")
        return case, solve_creeping(case)
    finally:
        database.delValue("petgran_tol")


def test_drag_two_ways_and_the_whole_balance(fastest):
    """The drag from the recovered stress on the cylinder and from the discrete
    momentum balance agree (1.8 % on this coarse mesh, 0.8 % at h_min = D/80:
    bench/cylinder); the forces of the grains on the cylinder and the walls,
    from the balance, add up to gravity plus the outlet's pressure force."""
    case, solution = fastest
    disc, u, lam = solution.disc, solution.velocity, solution.stress
    assert solution.statistics["converged"]
    balance = postprocess.boundary_reaction(disc, u, lam, "cylinder")
    stress = postprocess.boundary_force(disc, u, lam, "cylinder", 1.0 / case["rheology"]["re"])
    assert balance[0] > 0.5                                    # along the flow, about 0.9
    assert abs(stress[0] - balance[0]) <= 0.08 * balance[0]
    assert abs(balance[1]) <= 0.02 * balance[0]                # symmetric about y = 0
    walls = postprocess.boundary_reaction(disc, u, lam, "walls")
    area = disc.basis.dx.sum()
    gravity = area * np.asarray(case["forcing"]["gravity"])
    outlet = np.array([-case["boundary"]["outlet"]["pressure"] * 1.0, 0.0])   # −p n over the width 1
    np.testing.assert_allclose(balance + walls, gravity + outlet, rtol=1e-9, atol=1e-9)


def test_fastest_flow_moves_and_dilates(fastest):
    """U∞ = −(inlet flux) about 1.5 (1.47 by the interior point at FB < 1e-6 on
    this mesh size); more leaves than enters: the Drucker–Prager flow dilates."""
    _, solution = fastest
    disc, u = solution.disc, solution.velocity
    inflow = -(postprocess.flux_functional(disc, "inlet") @ u)
    outflow = postprocess.flux_functional(disc, "outlet") @ u
    assert 1.3 < inflow < 1.7
    assert outflow > inflow


def test_wake_pressure_is_zero(fastest):
    """Behind the cylinder the grains separate: the cell pressure there is zero
    to the solver's tolerance (p ≤ 1e-3 max p), not negative."""
    _, solution = fastest
    disc = solution.disc
    _, cells = postprocess.stress_fields(disc, solution.stress)
    p = cells["pressure"]
    centre = disc.mesh.p[:, disc.mesh.t].mean(axis=1)
    wake = (centre[0] > 2.2) & (centre[0] < 2.6) & (np.abs(centre[1]) < 0.1)
    assert wake.sum() >= 5
    assert np.abs(p[wake]).max() <= 1e-3 * p.max()
    assert p.min() >= -1e-6 * p.max()


def test_jammed_channel_does_not_flow(petsc_options):
    """p_ext = 0.6 holds the grains (the interior point, FB < 1e-6): no flux,
    a static drag."""
    petsc_options.set("petgran_solver", "interior_point")
    petsc_options.set("petgran_tol", 1e-6)
    case = cylinder("boundary.outlet.pressure=0.6")
    solution = solve_creeping(case)
    disc, u = solution.disc, solution.velocity
    assert abs(postprocess.flux_functional(disc, "inlet") @ u) <= 1e-6
    assert np.abs(u).max() <= 1e-5
    assert postprocess.boundary_reaction(disc, u, solution.stress, "cylinder")[0] > 0.1


@pytest.mark.parametrize("override, words", [
    ('report.forces=["cylindre"]', "report: boundary 'cylindre' is not on the mesh"),
    ("report.fluxes=inlet", "report.fluxes must be a list of boundary names"),
    ("report.drag=[]", "unknown key 'report.drag'"),
])
def test_report_inputs(override, words, tmp_path):
    from petgran.run import run_case
    with pytest.raises(InputError) as err:
        run_case(cylinder(override), tmp_path / "out")
    assert words in str(err.value) and "\n" not in str(err.value)
