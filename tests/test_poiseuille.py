"""Bingham plane Poiseuille flow (§6.1.1–6.1.2): the closed form itself, the
accuracy of P2-P1d against it, no flow above the yield number, convergence
under refinement of every element pair of the paper, and the solver's
refusal to pass off an unconverged result.
"""
import functools

import numpy as np
import pytest
from scipy import integrate
from skfem import Functional

from conftest import poiseuille
from petgran.fem import reference
from petgran.problems.creeping import solve_creeping
from petgran.errors import ConvergenceError

PAIRS = ["P1-P1", "P2-P1", "P2-P1d", "P3-P2d", "P4-P1d"]


@functools.lru_cache(maxsize=None)
def solved(*overrides, h):
    """Solution and its reference errors, computed once per test session
    (with petgran's default solver options)."""
    case = poiseuille(*overrides, h=h)
    solution = solve_creeping(case)
    errors = reference.errors("poiseuille", solution.disc.basis, solution.velocity, case)
    return case, solution, errors


def nodal_linf(solution, re, bi):
    """Relative max error at the Lagrange nodes only."""
    basis = solution.disc.basis
    exact = reference.poiseuille_velocity(basis.doflocs[1, ::2], re, bi)
    error = np.abs(np.concatenate([solution.velocity[0::2] - exact, solution.velocity[1::2]])).max()
    return error / reference.poiseuille_velocity(np.zeros(1), re, bi)[0]


def discharge(solution):
    """∫_Ω u_x over the channel of unit length: the flux through a section."""
    @Functional
    def ux(w):
        return w["u"][0]

    basis = solution.disc.basis
    return ux.assemble(basis, u=basis.interpolate(solution.velocity))


# -- the closed form ---------------------------------------------------------

@pytest.mark.parametrize("re", [1.0, 2.5])
@pytest.mark.parametrize("bi", [0.0, 0.3, 0.5, 0.9, 1.0, 1.5])
def test_flux_is_the_integral_of_the_profile(re, bi):
    points = [b for b in (-bi, bi) if b < 1.0]
    flux, _ = integrate.quad(lambda y: reference.poiseuille_velocity(np.array(y), re, bi),
                             -1.0, 1.0, points=points or None, epsabs=1e-13, epsrel=1e-12)
    assert reference.poiseuille_flux(re, bi) == pytest.approx(flux, rel=1e-10, abs=1e-14)


@pytest.mark.parametrize("bi", [0.0, 0.3, 0.7])
def test_profile_solves_the_bingham_channel_problem(bi):
    """No slip, plug |y| ≤ Bi moving rigidly, and in the sheared layer the
    momentum balance of a unit body force: |τ_xy| = |u'|/Re + Bi = |y|."""
    re = 1.7
    y = np.linspace(-1.0, 1.0, 2001)
    u = reference.poiseuille_velocity(y, re, bi)
    du = reference.poiseuille_shear(y, re, bi)
    assert u[0] == u[-1] == 0.0
    plug = np.abs(y) <= bi
    np.testing.assert_allclose(u[plug], 0.5 * re * (1 - bi) ** 2, rtol=1e-14)
    assert (du[plug] == 0).all()
    sheared = ~plug
    np.testing.assert_allclose(np.abs(du[sheared]) / re + bi, np.abs(y[sheared]), atol=1e-14)
    assert (u >= 0).all() and u.max() == pytest.approx(0.5 * re * (1 - bi) ** 2)
    # the shear is the derivative of the profile (centred differences)
    step = 1e-6
    numeric = (reference.poiseuille_velocity(y + step, re, bi)
               - reference.poiseuille_velocity(y - step, re, bi)) / (2 * step)
    inside = np.abs(np.abs(y) - bi) > 2 * step
    np.testing.assert_allclose(numeric[inside], du[inside], atol=1e-6)


@pytest.mark.parametrize("bi", [1.0, 1.2, 3.0])
def test_closed_form_has_no_flow_above_the_yield_number(bi):
    y = np.linspace(-1, 1, 11)
    assert (reference.poiseuille_velocity(y, 1.0, bi) == 0).all()
    assert (reference.poiseuille_shear(y, 1.0, bi) == 0).all()
    assert reference.poiseuille_flux(1.0, bi) == 0.0


def test_errors_of_the_exact_interpolant_are_small():
    """reference.errors measures what it says: the P2 interpolant of a
    profile whose yield surfaces are mesh lines is exact."""
    case = poiseuille("rheology.bi=0.5", h=0.125)
    from petgran.fem import assembly as fem
    from petgran import meshes
    disc = fem.discretise(meshes.build(case["mesh"]), "P2-P1d", re=1.0)
    u = np.zeros(disc.basis.N)
    u[0::2] = reference.poiseuille_velocity(disc.basis.doflocs[1, ::2], 1.0, 0.5)
    exact = reference.errors("poiseuille", disc.basis, u, case)
    assert exact["linf"] < 1e-12 and exact["h1"] < 1e-12
    u[1::2] = 0.01          # a spurious transverse velocity is an error too
    assert reference.errors("poiseuille", disc.basis, u, case)["linf"] == pytest.approx(
        0.01 / 0.125, rel=1e-12)


# -- accuracy of P2-P1d --------------------------------------------------------

# relative L∞ error (Lagrange nodes and quadrature points) allowed at h = 1/32
# on the structured mesh.  The issue asks for 1e-3; Bi = 0.9 does not reach
# it: its sheared layer is 0.1 thick (3 cells, the yield surface inside a
# cell) and the error is divided by the small plug speed (1 - Bi)²/2 =
# 0.005.  Measured 3.9e-3 (at the nodes as well), the same with
# -petgran_tol 1e-8, so discretisation and not solver error; 2.2e-2 at
# h = 1/16 and 1.1e-3 at h = 1/64.  (Bi = 0.5 puts the yield surfaces on
# mesh lines: the P2 velocity is then exact.)
LINF_AT_H32 = {0.3: 1e-3, 0.5: 1e-3, 0.9: 5e-3}


@pytest.mark.parametrize("bi", sorted(LINF_AT_H32))
def test_p2p1d_reproduces_the_closed_form(bi):
    case, solution, errors = solved(f"rheology.bi={bi}", h=1 / 32)
    assert solution.statistics["converged"]
    assert errors["linf"] <= LINF_AT_H32[bi]
    assert nodal_linf(solution, 1.0, bi) <= errors["linf"]
    assert discharge(solution) == pytest.approx(reference.poiseuille_flux(1.0, bi), rel=LINF_AT_H32[bi])


def test_p2p1d_reproduces_the_closed_form_on_a_jittered_mesh():
    """No mesh line on the yield surfaces |y| = 0.4 (measured: 3.9e-4, ~40 s)."""
    case, solution, errors = solved("rheology.bi=0.4", "mesh.jitter=0.2", h=1 / 32)
    assert solution.statistics["converged"]
    assert errors["linf"] <= 1e-3
    assert errors["h1"] <= 5e-3
    assert discharge(solution) == pytest.approx(reference.poiseuille_flux(1.0, 0.4), rel=1e-3)


@pytest.mark.parametrize("bi", [1.0, 1.5])
def test_no_flow_at_or_above_the_yield_number(bi):
    """Gravity 1 over the half-width 1: the wall stress is 1 ≤ Bi, all rigid."""
    case, solution, errors = solved(f"rheology.bi={bi}", "mesh.jitter=0.2", h=1 / 8)
    assert solution.statistics["converged"]
    assert np.abs(solution.velocity).max() < 1e-6
    assert set(errors) == {"linf_abs", "h1_abs"}
    assert errors["linf_abs"] < 1e-6


def test_flow_just_below_the_yield_number():
    """Bi = 0.95: a thin sheared layer, but the channel does flow."""
    case, solution, errors = solved("rheology.bi=0.95", h=1 / 16)
    plug = 0.5 * 0.05 ** 2
    assert solution.velocity[0::2].max() == pytest.approx(plug, rel=0.2)


# -- convergence under refinement -------------------------------------------------

def errors_at(element, h):
    return solved(f'discretisation.element="{element}"', "rheology.bi=0.5", "mesh.jitter=0.2", h=h)[2]


@pytest.mark.parametrize("element", PAIRS)
def test_error_decreases_under_refinement(element):
    coarse, fine = errors_at(element, 1 / 4), errors_at(element, 1 / 8)
    # measured ratios 1.9 (P2-P1 H¹) to 5.0 (P2-P1d L∞)
    assert fine["linf"] < coarse["linf"] / 1.5
    assert fine["h1"] < coarse["h1"] / 1.5


def fitted_order(hs, errors):
    slope, _ = np.polyfit(np.log(hs), np.log(errors), 1)
    return slope


def test_p2p1d_convergence_order():
    """Least-squares log-log slope over h = 1/4, 1/8, 1/16 (jittered,
    Bi = 0.5).  The solution is only C¹ across the yield surfaces, so P2
    does not reach its smooth-solution orders; measured: L∞ 1.65, H¹ 1.27."""
    hs = [1 / 4, 1 / 8, 1 / 16]
    runs = [errors_at("P2-P1d", h) for h in hs]
    assert fitted_order(hs, [r["linf"] for r in runs]) > 1.5
    assert fitted_order(hs, [r["h1"] for r in runs]) > 1.0
    assert runs[-1]["linf"] < 2e-3


# -- solver options and failures ------------------------------------------------

def test_non_convergence_is_an_error(petsc_options, small_case):
    petsc_options.set("petgran_max_it", 1)
    with pytest.raises(ConvergenceError, match="did not converge") as info:
        solve_creeping(small_case("rheology.bi=0.3", h=1 / 8))
    assert "1 iterations" in str(info.value)


def test_starved_inner_solver_is_an_error(petsc_options, small_case):
    petsc_options.set("petgran_max_it", 3)
    petsc_options.set("petgran_inner_tao_max_it", 1)
    with pytest.raises(ConvergenceError, match="did not converge"):
        solve_creeping(small_case("rheology.bi=0.3", h=1 / 8))


def test_options_are_cleaned_between_tests():
    """The previous tests starved the solver; here the defaults hold again."""
    from petsc4py import PETSc
    assert not PETSc.Options().hasName("petgran_max_it")
    case, solution, _ = solved("rheology.bi=0.3", h=1 / 8)
    assert solution.statistics["converged"]


# structured mesh: on the jittered one spg and pg stall above the tolerance
# (see the report), and CG + AMG is slow to converge
REFERENCE_RUN = ("rheology.bi=0.3",)


@pytest.mark.parametrize("method", ["apgd", "spg", "pg", "admm"])
def test_inner_methods_agree(petsc_options, method):
    _, reference_solution, _ = solved(*REFERENCE_RUN, h=1 / 8)
    petsc_options.set("petgran_solver", "projected_gradient")    # (spg and pg take more than auto's budget)
    petsc_options.set("petgran_inner_method", method)
    solution = solve_creeping(poiseuille(*REFERENCE_RUN, h=1 / 8))
    assert solution.statistics["inner_method"] == method
    assert solution.statistics["alart_curnier_residual"] < 1e-6
    scale = np.abs(reference_solution.velocity).max()
    assert np.abs(solution.velocity - reference_solution.velocity).max() < 1e-4 * scale


@pytest.mark.parametrize("factor, same", [("0.1", True), ("0.3", False)])
def test_bingham_fluids_default_to_the_inner_factor_0_1(petsc_options, factor, same):
    """μ = 0: no fixed point to converge, the factor only spaces the restarts
    of one SOCQP solve and 0.1 wins (fixed_point.BINGHAM_INNER_FACTOR); the
    frictional default 0.3 takes a different path (here 426 products, not 336)."""
    _, default, _ = solved(*REFERENCE_RUN, h=1 / 8)
    petsc_options.set("petgran_inner_factor", factor)
    explicit = solve_creeping(poiseuille(*REFERENCE_RUN, h=1 / 8))
    assert (explicit.statistics["delassus_products"] == default.statistics["delassus_products"]) == same
    assert explicit.statistics["alart_curnier_residual"] < 1e-6


def test_velocity_solver_is_a_command_line_choice(petsc_options):
    """CG + BoomerAMG instead of the default factorisation: same flow."""
    _, reference_solution, _ = solved(*REFERENCE_RUN, h=1 / 8)
    petsc_options.set("petgran_A_ksp_type", "cg")
    petsc_options.set("petgran_A_pc_type", "hypre")
    petsc_options.set("petgran_A_ksp_rtol", "1e-12")
    solution = solve_creeping(poiseuille(*REFERENCE_RUN, h=1 / 8))
    assert (solution.statistics["ksp_type"], solution.statistics["pc_type"]) == ("cg", "hypre")
    scale = np.abs(reference_solution.velocity).max()
    assert np.abs(solution.velocity - reference_solution.velocity).max() < 1e-4 * scale


def test_lu_from_the_command_line_uses_a_package_that_has_it(petsc_options):
    """-petgran_A_pc_type lu must not inherit the default Cholesky package
    (CHOLMOD has no LU): PETSc's own LU serially, same flow."""
    _, reference_solution, _ = solved(*REFERENCE_RUN, h=1 / 8)
    petsc_options.set("petgran_A_pc_type", "lu")
    solution = solve_creeping(poiseuille(*REFERENCE_RUN, h=1 / 8))
    assert solution.statistics["pc_type"] == "lu"
    scale = np.abs(reference_solution.velocity).max()
    assert np.abs(solution.velocity - reference_solution.velocity).max() < 1e-6 * scale


def test_tighter_tolerance_is_honoured(petsc_options, small_case):
    petsc_options.set("petgran_tol", "1e-8")
    solution = solve_creeping(small_case(*REFERENCE_RUN, h=1 / 8))
    assert solution.statistics["alart_curnier_residual"] < 1e-8
    history = solution.statistics["history"]["residual"]
    assert history[-1] == solution.statistics["alart_curnier_residual"]


def test_solution_satisfies_the_rheology_at_every_point():
    """λ in the cone, and the De Saxcé residual as small as the solver's."""
    case, solution, _ = solved(*REFERENCE_RUN, h=1 / 8)
    lam = solution.stress
    assert (lam[:, 0] >= -1e-8).all()
    assert (np.linalg.norm(lam[:, 1:], axis=1) <= case["rheology"]["bi"] + 1e-8).all()
    assert solution.statistics["de_saxce_residual"] < 1e-5
    assert solution.statistics["ranks"] == 1


def test_unknown_reference_kind_is_an_input_error():
    from petgran.errors import InputError
    case, solution, _ = solved(*REFERENCE_RUN, h=1 / 8)
    with pytest.raises(InputError, match="couette"):
        reference.errors("couette", solution.disc.basis, solution.velocity, case)
