"""The Bagnold layer on an incline (§6.1.3): the closed forms, the viscosity
fixed point η = |D(u)| against them, the layer at rest below arctan μ, the
hard angles either side of it, and the inputs of the scene."""
import math

import numpy as np
import pytest
from scipy import integrate

from conftest import CASES
from petgran.errors import ConvergenceError, InputError
from petgran.fem import reference
from petgran.io import case as case_io
from petgran.problems.creeping import build_mesh, discretise_on, solve_creeping
from petgran.problems.viscosity import solve_rate_viscosity

BAGNOLD = CASES / "bagnold.toml"
MU = 0.5


def bagnold(slope, *overrides, h=0.125):
    """The Bagnold case at tan α = slope·μ, mesh size h."""
    alpha = math.atan(slope * MU)
    return case_io.load(BAGNOLD, [f"mesh.h={h}", f"forcing.gravity=[{math.sin(alpha)!r}, {-math.cos(alpha)!r}]",
                                  *overrides])


@pytest.fixture
def case_tolerance(petsc_options):
    """The case file's stopping test (FB < 1e-4), which the CLI would set."""
    petsc_options.set("petgran_tol", 1e-4)


@pytest.mark.parametrize("law", ["strain_rate", "constant"])
def test_closed_form_solves_the_layer(law):
    """u(0) = 0, u'(1) = 0 and the momentum balance (η u')' = −s of §6.1.3,
    with η = |D(u)| = u'/2 or η = 1/Re, by finite differences."""
    case = bagnold(1.3, f"viscosity.law={law}", "rheology.re=2.0")
    s = reference.bagnold_driving(case)
    assert s == pytest.approx(math.sin(math.atan(0.65)) - MU * math.cos(math.atan(0.65)))
    y = np.linspace(0.05, 0.95, 19)
    step = 1e-5
    u, shear = reference.bagnold_profile(y, case)
    numeric = (reference.bagnold_profile(y + step, case)[0] - reference.bagnold_profile(y - step, case)[0]) / (2 * step)
    np.testing.assert_allclose(shear, numeric, rtol=1e-7)
    eta = (lambda yy: 0.5 * reference.bagnold_profile(yy, case)[1]) if law == "strain_rate" else (lambda yy: 0.5)
    flux = lambda yy: eta(yy) * reference.bagnold_profile(yy, case)[1]       # η u'
    balance = (flux(y + step) - flux(y - step)) / (2 * step)
    np.testing.assert_allclose(balance, -s, rtol=1e-6)
    assert reference.bagnold_profile(0.0, case)[0] == 0.0
    assert reference.bagnold_profile(1.0, case)[1] == 0.0


def test_reference_stress_is_in_equilibrium_with_gravity():
    """∇·σ + g = 0 for the σ_ext of the upstream and downstream boundaries,
    zero traction on the free surface, and |τ|/p = tan α."""
    case = bagnold(1.1)
    sigma = reference.reference_stress(case)
    g = case["forcing"]["gravity"]
    x = np.array([[0.3, 0.7], [0.2, 0.9]])
    step = 1e-6
    div_y = (sigma(x + [[0], [step]]) - sigma(x - [[0], [step]])) / (2 * step)
    np.testing.assert_allclose(div_y[:, 1] + np.array(g)[:, None], 0.0, atol=1e-8)
    assert np.abs(sigma(np.array([[0.5], [1.0]]))).max() == 0.0
    s = sigma(np.array([[0.5], [0.25]]))[..., 0]
    assert s[0, 1] / -s[1, 1] == pytest.approx(1.1 * MU)


def test_traction_from_the_reference_is_assembled():
    """The load of traction = "reference" is ∫ σ_ext n · v on the boundary:
    against the constant-traction boundaries, with v ≡ e_x and v ≡ e_y the
    total forces ∫ σ_ext n over the left and right sides."""
    case = bagnold(1.1)
    disc = discretise_on(build_mesh(case), case)
    free = case_io.load(BAGNOLD, ["mesh.h=0.125", "boundary.left.traction=[0.0, 0.0]",
                                  "boundary.right.traction=[0.0, 0.0]", f"forcing.gravity={case['forcing']['gravity']}"])
    disc_free = discretise_on(build_mesh(free), free)
    surface = disc.l - disc_free.l
    gx, gy = case["forcing"]["gravity"]
    # left (n = -e_x): -∫(σ_xx, σ_xy) dy = -(g_y, g_x)/2; right: the opposite; per side
    left_x = integrate.quad(lambda y: -gy * (1 - y), 0, 1)[0]
    assert surface[0::2].sum() == pytest.approx(0.0, abs=1e-12)            # the two sides cancel
    nodes = disc.basis.doflocs[0, 0::2]
    assert surface[0::2][nodes < 0.5].sum() == pytest.approx(left_x, rel=1e-10)
    assert surface[1::2][nodes < 0.5].sum() == pytest.approx(-gx / 2, rel=1e-10)


@pytest.mark.parametrize("slope", [1.1, 1.5])
def test_bagnold_profile_within_one_percent(slope, case_tolerance):
    """η = |D(u)|: relative L∞ error ≤ 1 % on the coarse mesh h = 1/8
    (about 0.2 % measured), in a dozen viscosity iterations or fewer."""
    case = bagnold(slope)
    solution = solve_rate_viscosity(case)
    errors = reference.errors("bagnold", solution.disc.basis, solution.velocity, case)
    assert errors["linf"] <= 1e-2
    stats = solution.statistics
    assert stats["viscosity_stop"] == "velocity change"
    assert 3 <= stats["viscosity_iterations"] <= 20
    changes = stats["viscosity_history"]["velocity_change"]
    assert changes[-1] <= 1e-4 and changes[-1] < changes[1] / 100
    eta = solution.cell_fields["viscosity"]
    assert eta.min() > 0 and eta.max() < 1.0                 # from η = 1/Re = 1 down to |D(u)| ≤ u'(0)/2


def test_constant_viscosity_half_parabola(case_tolerance):
    case = bagnold(1.1, "viscosity.law=constant")
    solution = solve_creeping(case)
    assert reference.errors("bagnold", solution.disc.basis, solution.velocity, case)["linf"] <= 1e-2


def test_just_above_arctan_mu_flows(case_tolerance):
    """tan α = 1.05 μ: a slow layer (top speed 0.14), still within 1 %."""
    case = bagnold(1.05)
    solution = solve_rate_viscosity(case)
    assert solution.statistics["viscosity_stop"] == "velocity change"
    assert reference.errors("bagnold", solution.disc.basis, solution.velocity, case)["linf"] <= 1e-2


@pytest.mark.parametrize("slope", [0.95, 0.9])
def test_below_arctan_mu_no_flow(slope, case_tolerance):
    """Below arctan μ the layer is at rest: the fixed point stops after its
    first solve, whose ‖u‖∞ is the solver's noise (3e-5 measured at 0.95μ),
    below viscosity.rigid = 1e-3 of the stress-free layer's ‖A⁻¹l‖∞ = 0.27."""
    case = bagnold(slope)
    solution = solve_rate_viscosity(case)
    assert solution.statistics["viscosity_stop"] == "no flow"
    assert solution.statistics["viscosity_iterations"] == 1
    assert np.abs(solution.velocity).max() <= 2e-4


def test_plain_update_is_a_two_cycle(case_tolerance):
    """relaxation = 1 (η ← |D(u)|) oscillates between two profiles: the fixed
    point says so instead of returning one of them."""
    case = bagnold(1.1, "viscosity.relaxation=1.0", "viscosity.max_it=8")
    with pytest.raises(ConvergenceError, match="viscosity fixed point: the velocity still changes"):
        solve_rate_viscosity(case)


@pytest.mark.parametrize("override, words", [
    ("viscosity.law=shear", "viscosity.law must be one of"),
    ("viscosity.relaxation=0", "viscosity.relaxation must be in (0, 1]"),
    ("viscosity.max_it=0", "viscosity.max_it must be a positive integer"),
    ("viscosity.tol=-1", "viscosity.tol must be positive"),
    ("viscosity.rigid=1", "viscosity.rigid must be in [0, 1)"),
    ("viscosity.omega=0.5", "unknown key 'viscosity.omega'"),
    ("boundary.left.traction=[1.0]", "boundary.left.traction must be a list of 2 finite numbers"),
    ("reference.kind=poiseuille", 'traction = "reference" needs a [reference] kind with a stress field'),
    ("rheology.bi=0.1", None),
])
def test_bad_input_one_clear_line(override, words):
    if words is None:                               # bi > 0 passes the case, the reference refuses it
        with pytest.raises(InputError, match="rheology.bi must be 0"):
            solve_creeping(bagnold(1.1, override))
        return
    with pytest.raises(InputError) as err:
        bagnold(1.1, override)
    assert words in str(err.value) and "\n" not in str(err.value)


def test_strain_rate_viscosity_refuses_inertia():
    with pytest.raises(InputError, match="creeping-flow fixed point"):
        bagnold(1.1, "time.dt=0.1", "time.final_time=1.0")
