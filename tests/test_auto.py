"""The default solver, -petgran_solver auto (issue 17, item 2): the
first-order path where it converges, handed over to the primal-dual interior
point where it stops above the tolerance, on the silo of Table 2 (Mesh 1)."""
import numpy as np
import pytest

from conftest import CASES, OptionsGuard
from petgran.errors import ConvergenceError, InputError
from petgran.io import case as cases
from petgran.problems.creeping import solve_creeping

SILO = CASES / "silo_creeping.toml"


def solve(*overrides, **settings):
    guard = OptionsGuard()
    for name, value in settings.items():
        guard.set(f"petgran_{name}", value)
    try:
        return solve_creeping(cases.load(SILO, list(overrides)))
    finally:
        guard.restore()


def relative_difference(u, v):
    return np.abs(u - v).max() / np.abs(v).max()


def test_where_the_first_order_path_converges_auto_is_that_path():
    auto, first = solve(tol=1e-2), solve(solver="projected_gradient", tol=1e-2)
    assert "handed_over" not in auto.statistics and auto.statistics["solver"] == "projected_gradient"
    assert auto.statistics["delassus_products"] == first.statistics["delassus_products"]
    assert np.array_equal(auto.velocity, first.velocity)


def test_a_stagnating_first_order_path_hands_over_to_the_interior_point():
    """μ = 1 at FB 1e-6: the first-order path stagnates near FB 0.15
    (measured: 42 iterations, 0.6 s); the Cadoux form, the default form at
    μ ≥ 0.9, converges from its own cold start: the solution asked of it
    directly."""
    auto = solve("rheology.mu=1.0", tol=1e-6)
    stats, before = auto.statistics, auto.statistics["handed_over"]
    assert before["solver"] == "projected_gradient" and before["residual"] > 1e-2
    assert before["delassus_products"] > 0 and stats["delassus_products"] >= before["delassus_products"]
    assert stats["solver"] == "primal_dual" and stats["primal_dual_form"] == "cadoux"
    assert stats["fischer_burmeister_residual"] < 1e-6
    direct = solve("rheology.mu=1.0", solver="primal_dual", tol=1e-6)
    assert direct.statistics["primal_dual_form"] == "cadoux"
    assert relative_difference(auto.velocity, direct.velocity) < 1e-12


def test_when_both_stop_the_message_tells_both():
    with pytest.raises(ConvergenceError, match=r"first-order solver stopped at fischer_burmeister residual .* after 1 "
                       r"fixed-point iterations; handed over to the primal-dual interior point \(coulomb form\): "
                       r".*after 1 iterations; raise -petgran_max_it"):
        solve(tol=1e-6, max_it=1)


def test_a_slow_first_order_path_hands_over_once_its_products_are_spent():
    """Bingham Bi = 0.95 at AC 1e-6: the first-order path converges, slowly
    (measured: 6841 products, 9.5 s, against the interior point's 0.95 s);
    past -petgran_auto_products (here 500) the interior point solves it from
    its own cold start: the solution asked of it directly."""
    bingham = ("rheology.mu=0.0", "rheology.bi=0.95")
    auto = solve(*bingham, residual="alart_curnier", tol=1e-6, auto_products=500)
    stats, before = auto.statistics, auto.statistics["handed_over"]
    assert before["budget_spent"] and before["delassus_products"] >= 500 and before["residual"] > 1e-6
    assert stats["solver"] == "primal_dual" and stats["alart_curnier_residual"] < 1e-6
    direct = solve(*bingham, solver="primal_dual", residual="alart_curnier", tol=1e-6)
    assert relative_difference(auto.velocity, direct.velocity) < 1e-12


def test_where_the_interior_point_fails_after_the_hand_over_the_first_order_path_resumes():
    """μ = 0.7 at FB 1e-2: the first-order path converges (measured: 1837
    products), the Coulomb form stalls (FB 7.9e-2); handed over after 300
    products (FB 5.9e-2), the first-order path then goes on from where it
    stopped (measured: 1592 more products, the velocity 4.3e-2 from the
    first-order path's alone: both at FB < 1e-2)."""
    auto = solve("rheology.mu=0.7", tol=1e-2, auto_products=300)
    stats = auto.statistics
    assert stats["handed_over"]["budget_spent"] and "did not converge" in stats["primal_dual_failure"]
    assert stats["solver"] == "projected_gradient" and stats["fischer_burmeister_residual"] < 1e-2
    assert stats["delassus_products"] > stats["handed_over"]["delassus_products"]
    first = solve("rheology.mu=0.7", solver="projected_gradient", tol=1e-2)
    assert relative_difference(auto.velocity, first.velocity) < 0.1     # both at FB < 1e-2


def test_a_negative_hand_over_budget_is_refused():
    with pytest.raises(InputError, match="auto_products must be >= 0"):
        solve(auto_products=-1)
