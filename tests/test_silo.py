"""The creeping silo of §6.4 (Fig. 8) on Mesh 1 and its hard cases: every
solver agrees with the others, and each hard case either converges within a
bounded budget or stops early saying why (issue 3, item 6).
"""
import functools

import numpy as np
import pytest

from conftest import CASES, OptionsGuard
from petgran.io import case as cases
from petgran.problems.creeping import solve_creeping
from petgran.errors import ConvergenceError, InputError
from petgran.solvers.cadoux import STALL_WINDOW
from petgran.solvers.inner import FOLD_WINDOW

SILO = CASES / "silo_creeping.toml"
FB_TOL = 1e-3


@pytest.fixture(autouse=True)
def _first_order_path(petsc_options):
    """These are the first-order path's tests: no hand-over of the default's."""
    petsc_options.set("petgran_solver", "projected_gradient")


def silo(*overrides):
    return cases.load(SILO, list(overrides))


def relative_difference(u, v):
    return np.abs(u - v).max() / np.abs(v).max()


@functools.lru_cache(maxsize=None)
def interior_point(*overrides, tol=FB_TOL):
    """The Clarabel baseline (Alg. 3), solved once per session."""
    guard = OptionsGuard()
    guard.set("petgran_solver", "interior_point")
    guard.set("petgran_residual", "alart_curnier" if "rheology.mu=0.0" in overrides else "fischer_burmeister")
    guard.set("petgran_tol", tol)
    try:
        return solve_creeping(silo(*overrides))
    finally:
        guard.restore()


def test_mesh_1_has_the_papers_size_and_boundaries():
    solution = interior_point()
    vertices = solution.disc.mesh.p.shape[1]
    assert abs(vertices - 670) / 670 < 0.05
    assert set(solution.disc.mesh.boundaries) >= {"axis", "wall", "top", "outlet"}


@pytest.mark.parametrize("method, tol, agreement", [
    ("default", FB_TOL, 1e-2),  # folded ADMM, then the Cadoux loop with APGD
    ("apgd", FB_TOL, 1e-2),
    ("admm", 1e-2, 5e-2),
    ("spg", 1e-2, 5e-2),       # slower methods at the looser tolerance of Table 2's quick run
    ("pg", 1e-2, 5e-2),
])
def test_every_dual_method_matches_the_interior_point_baseline(petsc_options, method, tol, agreement):
    """Each inner method in the Cadoux loop alone (no folded first solve),
    and the default."""
    petsc_options.set("petgran_residual", "fischer_burmeister")
    petsc_options.set("petgran_tol", tol)
    if method != "default":
        petsc_options.set("petgran_inner_fold", 0)
        petsc_options.set("petgran_inner_method", method)
    dual = solve_creeping(silo())
    ip = interior_point()
    assert dual.statistics["fischer_burmeister_residual"] < tol
    assert ip.statistics["fischer_burmeister_residual"] < FB_TOL
    # a budget, not a count: below FB 5e-3 the path follows the CPU's rounding (apgd at
    # FB < 1e-3: 1821 products on an AMD EPYC, 3719 on an Intel Xeon of the same kind)
    assert dual.statistics["fixed_point_iterations"] <= 150
    assert dual.statistics["delassus_products"] <= 8000
    # the velocities agree to the size the tolerances allow
    assert relative_difference(dual.velocity, ip.velocity) < agreement
    assert np.abs(ip.velocity).max() > 0.1          # the silo does flow


def test_anderson_acceleration_saves_fixed_point_iterations(petsc_options):
    petsc_options.set("petgran_inner_fold", 0)            # the Cadoux loop from the start
    petsc_options.set("petgran_residual", "fischer_burmeister")
    petsc_options.set("petgran_tol", 1e-2)
    accelerated = solve_creeping(silo()).statistics["fixed_point_iterations"]
    petsc_options.set("petgran_anderson_depth", 0)
    relaxed = solve_creeping(silo()).statistics["fixed_point_iterations"]
    assert accelerated < relaxed


def test_both_warm_starts_reach_the_same_solution(petsc_options):
    """The secant prediction only moves the start of each inner solve (its
    saving is a benchmark figure: Table 2's "warm start previous" rows)."""
    petsc_options.set("petgran_residual", "fischer_burmeister")
    petsc_options.set("petgran_tol", FB_TOL)
    secant = solve_creeping(silo())
    petsc_options.set("petgran_warm_start", "previous")
    previous = solve_creeping(silo())
    for solution in (secant, previous):
        assert solution.statistics["fischer_burmeister_residual"] < FB_TOL
    assert relative_difference(secant.velocity, previous.velocity) < 5e-3


def test_outer_test_inside_the_inner_solve_ends_the_solve_earlier(petsc_options):
    """The outer check stops the whole solve once the outer test passes, so
    the iterates up to there are the ones without it: never more Delassus
    products, the same solution to tolerance, and fewer products in all.
    Where it saves depends on the path (Mesh 1: 331/503/741 products with
    it against 348/511/873 without), so three tolerances are summed."""
    petsc_options.set("petgran_residual", "fischer_burmeister")
    products = {True: 0, False: 0}
    for tol in (5e-3, 3e-3, 2e-3):
        petsc_options.set("petgran_tol", tol)
        petsc_options.set("petgran_inner_outer_check", 5)
        checked = solve_creeping(silo())
        petsc_options.set("petgran_inner_outer_check", 0)
        unchecked = solve_creeping(silo())
        assert checked.statistics["fischer_burmeister_residual"] < tol
        assert checked.statistics["delassus_products"] <= unchecked.statistics["delassus_products"]
        assert relative_difference(checked.velocity, unchecked.velocity) < 5 * tol
        products[True] += checked.statistics["delassus_products"]
        products[False] += unchecked.statistics["delassus_products"]
    assert products[True] < products[False]


def test_a_stall_near_the_tolerance_is_left_with_tighter_inner_solves(petsc_options):
    """Inner factor 0.5 at FB < 1e-3 stalls near 1.5e-3 on Mesh 1 when kept
    (measured: stopped by the stagnation test after 110 iterations); after
    STALL_WINDOW iterations without a 10% gain the factor drops to 0.1
    (the Cadoux loop from the first solve)."""
    petsc_options.set("petgran_inner_fold", 0)
    petsc_options.set("petgran_residual", "fischer_burmeister")
    petsc_options.set("petgran_tol", FB_TOL)
    petsc_options.set("petgran_inner_factor", 0.5)
    solution = solve_creeping(silo())
    assert solution.statistics["fischer_burmeister_residual"] < FB_TOL
    assert solution.statistics["fixed_point_iterations"] > STALL_WINDOW


def test_folded_admm_solves_mesh_1_in_one_inner_solve(petsc_options):
    """At Table 2's tolerance the folded ADMM solve ends the whole solve
    (measured: 32 products) where the Cadoux loop with APGD takes 169."""
    petsc_options.set("petgran_residual", "fischer_burmeister")
    petsc_options.set("petgran_tol", 1e-2)
    folded = solve_creeping(silo())
    petsc_options.set("petgran_inner_fold", 0)
    cadoux = solve_creeping(silo())
    stats = folded.statistics
    assert stats["fischer_burmeister_residual"] < 1e-2
    assert stats["inner_fold_method"] == "admm" and stats["fixed_point_iterations"] == 1
    assert stats["delassus_products"] <= 60
    assert 2 * stats["delassus_products"] < cadoux.statistics["delassus_products"]
    assert relative_difference(folded.velocity, interior_point().velocity) < 5e-2
    # the fold's outer tests are its residual history (Fig. 15): in time order, ending below tol
    times, residuals = stats["fold_history"]["seconds"], stats["fold_history"]["residual"]
    assert len(times) >= stats["inner_fold_iterations"] - 1 and list(times) == sorted(times)
    assert residuals[-1] < 1e-2 < residuals[0]
    assert cadoux.statistics["fold_history"] == {"seconds": [], "residual": []}


def test_anderson_mixing_saves_folded_admm_products(petsc_options):
    """Anderson on the ADMM state (measured on Mesh 1: 32 products against
    43 without), and its memory is checked."""
    petsc_options.set("petgran_residual", "fischer_burmeister")
    petsc_options.set("petgran_tol", 1e-2)
    mixed = solve_creeping(silo()).statistics
    petsc_options.set("petgran_inner_admm_anderson", 0)
    plain = solve_creeping(silo()).statistics
    assert mixed["fischer_burmeister_residual"] < 1e-2 and plain["fischer_burmeister_residual"] < 1e-2
    assert mixed["fixed_point_iterations"] == plain["fixed_point_iterations"] == 1
    assert mixed["delassus_products"] < 0.9 * plain["delassus_products"]
    petsc_options.set("petgran_inner_admm_anderson", -1)
    with pytest.raises(InputError, match="admm_anderson must be >= 0"):
        solve_creeping(silo())


def test_a_stalled_fold_hands_over_to_the_cadoux_loop(petsc_options):
    """FB < 2e-3 on Mesh 1: the folded fixed point stalls above it, and the
    Cadoux loop with APGD, started afresh, finishes."""
    petsc_options.set("petgran_residual", "fischer_burmeister")
    petsc_options.set("petgran_tol", 2e-3)
    stats = solve_creeping(silo()).statistics
    assert stats["fischer_burmeister_residual"] < 2e-3
    assert stats["inner_fold_reason"] == "DIVERGED_USER"
    assert FOLD_WINDOW < stats["inner_fold_iterations"] < stats["inner_iterations"]
    assert stats["fixed_point_iterations"] > 1 and stats["inner_method"] == "apgd"


def test_the_loop_after_a_stalled_fold_defaults_to_the_inner_factor_0_2(petsc_options):
    """Below the fold's reach the Cadoux loop runs at the factor 0.2
    (fixed_point.FOLDED_INNER_FACTOR): the default takes the path of an
    explicit 0.2, not that of 0.3 (Mesh 1, FB < 2e-3: 741 products against
    1109)."""
    petsc_options.set("petgran_residual", "fischer_burmeister")
    petsc_options.set("petgran_tol", 2e-3)
    products = {}
    for factor in (None, 0.2, 0.3):
        if factor is not None:
            petsc_options.set("petgran_inner_factor", factor)
        stats = solve_creeping(silo()).statistics
        assert stats["fischer_burmeister_residual"] < 2e-3 and stats["inner_fold_reason"] == "DIVERGED_USER"
        products[factor] = stats["delassus_products"]
    assert products[None] == products[0.2] != products[0.3]


def test_admm_needs_the_viscous_form_to_be_the_strain_rate_gram(petsc_options):
    """bulk ≠ 1 adds a divergence term to A, so WΞW ≠ W: ADMM asked for is
    refused in one line; the default then does without the fold."""
    petsc_options.set("petgran_residual", "fischer_burmeister")
    petsc_options.set("petgran_tol", 1e-2)
    default = solve_creeping(silo("rheology.bulk=2.0"))
    assert default.statistics["inner_fold_method"] is None
    assert default.statistics["fischer_burmeister_residual"] < 1e-2
    petsc_options.set("petgran_inner_fold_method", "admm")
    with pytest.raises(InputError, match="needs A = H\\^T Xi H"):
        solve_creeping(silo("rheology.bulk=2.0"))


# -- hard cases ----------------------------------------------------------------

def test_nearly_rigid_large_friction_is_solved_by_the_interior_point():
    """μ = 1: the silo nearly jams (a thin flowing zone at the outlet)."""
    ip = interior_point("rheology.mu=1.0")
    assert ip.statistics["fischer_burmeister_residual"] < FB_TOL
    assert ip.statistics["fixed_point_iterations"] <= 10
    assert np.abs(ip.velocity).max() < 0.2 * np.abs(interior_point().velocity).max()


def test_large_friction_stagnation_is_reported_early(petsc_options):
    """μ = 1 with the dual solver: the Cadoux map stops contracting; the
    loop must stop well before -petgran_max_it and name the remedy."""
    petsc_options.set("petgran_solver", "projected_gradient")
    petsc_options.set("petgran_residual", "fischer_burmeister")
    petsc_options.set("petgran_tol", 1e-2)
    petsc_options.set("petgran_max_it", 200)
    with pytest.raises(ConvergenceError, match="stagnated.*pd_form cadoux") as info:
        solve_creeping(silo("rheology.mu=1.0"))
    iterations = int(str(info.value).split(" after ")[1].split()[0])
    assert iterations < 100


def test_bingham_yield_number_close_to_one(petsc_options):
    """μ = 0, Bi = 0.95 (Alart–Curnier residual: FB needs μ > 0)."""
    petsc_options.set("petgran_tol", 1e-4)
    dual = solve_creeping(silo("rheology.mu=0.0", "rheology.bi=0.95"))
    ip = interior_point("rheology.mu=0.0", "rheology.bi=0.95", tol=1e-4)
    assert dual.statistics["alart_curnier_residual"] < 1e-4
    assert dual.statistics["fixed_point_iterations"] <= 10
    assert relative_difference(dual.velocity, ip.velocity) < 1e-3


def test_high_reynolds_number_scales_the_velocity(petsc_options):
    """Re = 1000, Bi = 0: the creeping problem is homogeneous, so u scales
    with Re and the stress does not change — a nearly rigid-plastic limit
    the solver must meet in the same number of iterations."""
    petsc_options.set("petgran_residual", "fischer_burmeister")
    petsc_options.set("petgran_tol", 3e-3)
    slow = solve_creeping(silo())
    fast = solve_creeping(silo("rheology.re=1000.0"))
    assert fast.statistics["fischer_burmeister_residual"] < 3e-3
    # the same iterates up to rounding (measured: 22 and 22), which the fixed
    # point amplifies where the residual lingers near the tolerance (at FB < 1e-3
    # on Mesh 1: 54 and 63 iterations): within 10 %
    its = slow.statistics["fixed_point_iterations"], fast.statistics["fixed_point_iterations"]
    assert abs(its[0] - its[1]) <= 0.1 * its[0]
    assert relative_difference(fast.velocity / 1000.0, slow.velocity) < 1e-2


def test_outlet_corner_on_a_refined_mesh(petsc_options):
    """The velocity gradient is singular at the outlet corner (x = 1, y = 0);
    on Mesh 2 the dual solver must still converge within its budget."""
    petsc_options.set("petgran_residual", "fischer_burmeister")
    petsc_options.set("petgran_tol", 1e-2)
    petsc_options.set("petgran_max_it", 60)
    solution = solve_creeping(silo("mesh.vertices=2703"))
    assert solution.statistics["fischer_burmeister_residual"] < 1e-2
    # the flow leaves through the outlet: the fastest point is below the floor
    basis = solution.disc.basis
    speed = np.hypot(solution.velocity[0::2], solution.velocity[1::2])
    assert basis.doflocs[1, ::2][np.argmax(speed)] < 0.0
