"""petgran's primal-dual interior point (issue 17): the whole problem (35) at
once (the Coulomb form), from a cold start to FB < 1e-6 on the silo, and the
same answer as the Clarabel baseline; nearly rigid flows through the Cadoux
form (a convex SOCQP per shift)."""
import functools
import types

import numpy as np
import pytest
from mpi4py import MPI

from conftest import CASES, OptionsGuard
from petgran.errors import ConvergenceError, InputError
from petgran.io import case as cases
from petgran.problems.creeping import CreepingProblem, distribute_case, solve_creeping
from petgran.solvers.lorentz import nesterov_todd, step_to_boundary
from petgran.solvers.newton_system import NotPositiveDefinite, ReducedSystem
from petgran.solvers.point_laws import ShiftedCohesivePoints, ShiftedPoints
from petgran.solvers.primal_dual import INNER_WINDOW, PrimalDualSolver, accepts, inside_step

SILO = CASES / "silo_creeping.toml"
# Mesh 1 from a cold start: 34 iterations to FB < 1e-6 on an Intel Xeon
# (bench/primal_dual); the bound leaves room for another CPU's rounding
ITERATION_BOUND = 50


def silo(*overrides):
    return cases.load(SILO, list(overrides))


@functools.lru_cache(maxsize=None)
def solve(*overrides, solver="primal_dual", tol=1e-6, form="coulomb", residual=None):
    guard = OptionsGuard()
    guard.set("petgran_solver", solver)
    guard.set("petgran_tol", tol)
    if residual:
        guard.set("petgran_residual", residual)
    if solver == "primal_dual":
        guard.set("petgran_pd_form", form)
    try:
        return solve_creeping(silo(*overrides))
    finally:
        guard.restore()


def relative_difference(u, v):
    return np.abs(u - v).max() / np.abs(v).max()


def test_nesterov_todd_scaling_maps_both_points_to_one():
    rng = np.random.default_rng(0)
    x, z = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    x[:, 0] = np.linalg.norm(x[:, 1:], axis=1) + rng.uniform(0.01, 2, 50)
    z[:, 0] = np.linalg.norm(z[:, 1:], axis=1) + rng.uniform(0.01, 2, 50)
    W, W_inv, Q, v = nesterov_todd(x, z)
    assert np.allclose(np.einsum("nij,nj->ni", W_inv, x), v)
    assert np.allclose(np.einsum("nij,nj->ni", W, z), v)
    assert np.allclose(W @ W_inv, np.eye(3))
    assert np.allclose(Q, W @ W, rtol=1e-14, atol=0)


def test_step_to_boundary_lands_on_the_cone_surface():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(40, 3))
    x[:, 0] = np.linalg.norm(x[:, 1:], axis=1) + 0.5
    d = rng.normal(size=(40, 3)) * 3
    alpha = step_to_boundary(x, d)
    hit = np.isfinite(alpha)
    edge = x[hit] + alpha[hit, None] * d[hit]
    assert hit.any()
    assert np.allclose(edge[:, 0], np.linalg.norm(edge[:, 1:], axis=1), atol=1e-9)
    inside = x + 0.999 * np.where(hit, alpha, 1.0)[:, None] * d
    assert (inside[:, 0] >= np.linalg.norm(inside[:, 1:], axis=1)).all()


def test_a_step_that_rounds_onto_the_cone_boundary_is_shortened():
    """x one ulp inside L, moved along the cone's surface: in floating point
    x + d lands on the boundary (det = 0), so the step is cut until the NT
    scaling is finite, or to 0; a step well inside is kept whole."""
    edge = np.array([[1.0, np.nextafter(1.0, 0.0)], [1.0, 0.5]])
    along = np.array([[1.0, 1.0], [0.0, 0.0]])
    assert edge[0, 0] + along[0, 0] - (edge[0, 1] + along[0, 1]) == 0.0      # rounds onto the boundary
    positive, still = np.ones(2), np.zeros(2)
    alpha = inside_step(1.0, [positive], [still], [edge], [along], MPI.COMM_SELF)
    assert alpha < 1.0
    if alpha > 0:
        moved = edge + alpha * along
        assert (moved[:, 0] > np.abs(moved[:, 1])).all()
        assert np.isfinite(nesterov_todd(moved, moved)[3]).all()
    assert inside_step(0.7, [positive], [still], [np.array([[1.0, 0.5]])], [np.array([[0.1, 0.2]])],
                       MPI.COMM_SELF) == 0.7
    assert inside_step(1.0, [positive], [-2 * positive], [], [], MPI.COMM_SELF) == 0.25   # 1 - 2α > 0


def test_silo_mesh_1_reaches_fb_1e6_from_a_cold_start():
    solution = solve()
    stats = solution.statistics
    assert stats["solver"] == "primal_dual" and stats["converged"]
    assert stats["fischer_burmeister_residual"] < 1e-6
    assert stats["primal_dual_iterations"] <= ITERATION_BOUND
    assert stats["delassus_products"] == 0


def test_the_velocity_is_the_clarabel_baseline_one():
    """At FB < 1e-4 both interior points give the velocity to that accuracy."""
    ours, clarabel = solve(tol=1e-4), solve(solver="interior_point", tol=1e-4)
    assert relative_difference(ours.velocity, clarabel.velocity) < 1e-3
    # tightening to 1e-6 moves the velocity by less than the 1e-4 solutions differ
    assert relative_difference(solve().velocity, ours.velocity) < 1e-3


def test_continuous_stress_takes_the_coulomb_form_past_mu_0_57():
    """Mesh 1 in P2-P1d converges up to μ 0.57 and stalls from 0.58 on (FB
    3e-2; bench/primal_dual/friction.md); with P2-P1's continuous stress
    (fewer stress components than velocity dofs) μ = 0.7 reaches FB < 1e-6
    (32 iterations on an AMD EPYC)."""
    stats = solve("rheology.mu=0.7", "discretisation.element=P2-P1").statistics
    assert stats["converged"] and stats["fischer_burmeister_residual"] < 1e-6
    assert stats["primal_dual_iterations"] <= ITERATION_BOUND


def _silo_system(*overrides):
    case = silo("mesh.vertices=102", *overrides)
    disc, numbering, system = distribute_case(case)
    return CreepingProblem(disc, system, case["rheology"], numbering=numbering)


def test_the_newton_matrix_is_a_plus_ht_d_h_at_every_factorisation(petsc_options):
    """K = A + HᵀDH, D one random s × s block per point: as first built and
    again in the kept pattern (its values refreshed by a copy and an axpy),
    the Dirichlet rows (identity rows of A, empty columns of H) included."""
    petsc_options.set("petgran_solver", "primal_dual")
    problem = _silo_system()
    solver, A, H = problem.primal_dual, problem.A, problem.H
    assert solver.system.name == "reduced"                                  # P2-P1d
    n, s = solver.law.n, solver.s
    rng = np.random.default_rng(3)
    x, Ax = A.createVecs()
    Hx, DHx = H.createVecs()[1], H.createVecs()[1]
    expected, Kx = x.duplicate(), x.duplicate()
    x.array[:] = rng.normal(size=x.getLocalSize())
    for _ in range(2):
        D = rng.normal(size=(n, s, s))
        solver.system.factor(D)
        A.mult(x, Ax)
        H.mult(x, Hx)
        DHx.array[:] = np.einsum("nij,nj->ni", D, Hx.array.reshape(n, s)).ravel()
        H.multTranspose(DHx, expected)
        expected.axpy(1.0, Ax)
        solver.system.K.mult(x, Kx)
        assert np.allclose(Kx.array, expected.array, rtol=1e-12, atol=1e-12 * np.abs(expected.array).max())
    problem.destroy()


def test_the_augmented_step_is_the_reduced_one(petsc_options):
    """P2-P1 picks the augmented system by default; for the same D (random
    blocks, well conditioned) and right-hand side its δu is the reduced
    system's, at the first factorisation and at a later one."""
    petsc_options.set("petgran_solver", "primal_dual")
    problem = _silo_system("discretisation.element=P2-P1")
    solver = problem.primal_dual
    assert solver.system.name == "augmented"
    reduced = ReducedSystem(problem.A, problem.H, solver.Ht, solver.law.n, solver.s, "test_pd_", cholesky=False)
    n, s = solver.law.n, solver.s
    rng = np.random.default_rng(4)
    r, du = problem.A.createVecs()
    du_reduced = du.duplicate()
    for _ in range(2):
        D = np.eye(s) * rng.uniform(0.5, 2.0, (n, 1, 1)) + 0.1 * rng.normal(size=(n, s, s))
        c = rng.normal(size=(n, s))
        r.array[:] = rng.normal(size=r.getLocalSize())
        for system, out in ((solver.system, du), (reduced, du_reduced)):
            system.factor(D)
            system.solve(r, c, out)
        assert relative_difference(du.array, du_reduced.array) < 1e-9
    # a block singular in floating point (a cone pair at its boundary: rank one) is inverted after a shift of
    # 1e-14 of its size, and the step is still the reduced one
    D[0] = 0.0
    D[0, 0, 0] = 1e3
    for system, out in ((solver.system, du), (reduced, du_reduced)):
        system.factor(D)
        system.solve(r, c, out)
    assert relative_difference(du.array, du_reduced.array) < 1e-9
    reduced.destroy()
    problem.destroy()


@pytest.mark.parametrize("cohesion", [False, True])
def test_the_frozen_shift_block_is_symmetric_positive_definite(cohesion):
    """At a frozen shift the eliminated block D (δλ = c − D δγ) is
    ξ G⁻¹ W² G⁻¹, plus with cohesion ξ times a Schur complement of the
    Bingham pair's W²: symmetric positive definite, so K = A + HᵀDH is too."""
    rng = np.random.default_rng(2)
    n, s = 30, 3
    rows = 2 * n if cohesion else n
    y, z = rng.normal(size=(rows, s)), rng.normal(size=(rows, s))
    y[:, 0] = np.linalg.norm(y[:, 1:], axis=1) + rng.uniform(1e-6, 2, rows)
    z[:, 0] = np.linalg.norm(z[:, 1:], axis=1) + rng.uniform(1e-6, 2, rows)
    W = nesterov_todd(y, z)[0]
    xi, mu = rng.uniform(0.5, 2, n), rng.uniform(0.1, 1.0, n)
    points = (ShiftedCohesivePoints(xi, mu, rng.uniform(0.1, 1.0, n), np.zeros(n)) if cohesion else
              ShiftedPoints(xi, mu, np.zeros(n)))
    points.start(np.zeros((n, s)))
    zero = np.zeros((n, s))
    D = np.stack([-points.pointwise(None, W @ W, None, P_y=np.zeros((rows, s)), dg=np.eye(s)[j] + zero)[0]
                  for j in range(s)], axis=2)
    assert np.allclose(D, D.transpose(0, 2, 1))
    assert (np.linalg.eigvalsh(D) > 0).all()


def test_a_socqp_solve_ends_at_its_gap_or_stalled_below_the_floor():
    """-petgran_pd_inner_gap ends it at once; a τ stuck above the gap (μ = 0.5:
    near 5e-14) ends it after the window only below the floor (1e-10)."""
    solver = types.SimpleNamespace(inner_gap=1e-14)

    def ends_at(taus, infeasible=1e-16):
        seen = []
        for i, tau in enumerate(taus):
            if PrimalDualSolver._solved(solver, seen, tau, infeasible):
                return i
        return None

    assert ends_at([1.0, 1e-3, 1e-9, 1e-15]) == 3
    assert ends_at([1.0, 1e-3, 1e-15], infeasible=1e-3) is None          # not yet feasible
    stuck = [1.0, 1e-4, 1e-8, 1e-12] + [5e-14] * (INNER_WINDOW + 2)
    assert ends_at(stuck) == 4 + INNER_WINDOW            # first at 5e-14 at 4, not halved by 4 + window
    assert ends_at([1.0, 1e-3] + [1e-6] * 20) is None                    # stuck above the floor: not solved


def test_the_cadoux_form_solves_a_nearly_rigid_silo_as_clarabel_does():
    """μ = 1 (nearly rigid; the Coulomb form and the dual stall near FB 0.15):
    2 fixed-point iterations to FB < 1e-8 on this AMD EPYC, the velocity of
    Clarabel's Alg. 3 (the same fixed point, at FB < 1e-6) to 3e-6."""
    ours = solve("rheology.mu=1.0", form="cadoux", tol=1e-8)
    stats = ours.statistics
    assert stats["converged"] and stats["primal_dual_form"] == "cadoux"
    assert stats["fischer_burmeister_residual"] < 1e-8 and stats["fixed_point_iterations"] <= 6
    clarabel = solve("rheology.mu=1.0", solver="interior_point")
    assert relative_difference(ours.velocity, clarabel.velocity) < 1e-4


def test_a_cholesky_that_meets_a_non_positive_pivot_says_so(petsc_options):
    """The Cadoux form's K = A + HᵀDH by CHOLMOD: an indefinite D (here
    −1e12 I) is refused as NotPositiveDefinite, CHOLMOD's reason in one line."""
    petsc_options.set("petgran_solver", "primal_dual")
    problem = _silo_system("mesh.vertices=300")     # (on 102 vertices CHOLMOD's simplicial LDLᵀ factors it)
    solver = problem.primal_dual
    n, s = solver.law.n, solver.s
    system = ReducedSystem(problem.A, problem.H, solver.Ht, n, s, "petgran_pd_", cholesky=True)
    system.factor(np.tile(np.eye(s), (n, 1, 1)))                      # SPD: factored
    refused = "Cholesky factorisation .* failed: CHOLMOD detected that the matrix is not positive definite"
    with pytest.raises(NotPositiveDefinite, match=refused):
        system.factor(np.tile(-1e12 * np.eye(s), (n, 1, 1)))
    system.destroy()
    problem.destroy()


def test_the_cadoux_form_at_low_friction_ends_a_socqp_at_its_floor():
    """μ = 0.1 (1/μ² in D): each SOCQP's τ falls to ~1e-12, where K rounds to
    indefinite and CHOLMOD stops (a 300-vertex silo: from the first SOCQP
    on); that SOCQP ends there, below the floor, as a stalled step does, and
    the loop converges to the Coulomb form's velocity (it raised before)."""
    cadoux = solve("mesh.vertices=300", "rheology.mu=0.1", form="cadoux", tol=1e-3)
    assert cadoux.statistics["converged"] and cadoux.statistics["primal_dual_form"] == "cadoux"
    coulomb = solve("mesh.vertices=300", "rheology.mu=0.1", tol=1e-6)
    assert relative_difference(cadoux.velocity, coulomb.velocity) < 1e-2


def test_nearly_rigid_friction_stops_early_saying_why(petsc_options):
    """μ = 1: the Coulomb form stalls near FB 0.15 (a known limit, issue 17);
    it must stop well before its budget with the reason."""
    petsc_options.set("petgran_solver", "primal_dual")
    petsc_options.set("petgran_pd_form", "coulomb")
    petsc_options.set("petgran_tol", 1e-6)
    with pytest.raises(ConvergenceError, match="primal-dual interior point did not converge.*(stagnated|step)"):
        solve_creeping(silo("rheology.mu=1.0"))


@pytest.mark.parametrize("re", [1000.0])
def test_extreme_reynolds_numbers_scale_the_velocity(re):
    """Creeping flow is linear in Re at fixed μ (the stresses do not change)."""
    solution = solve(f"rheology.re={re}")
    assert solution.statistics["fischer_burmeister_residual"] < 1e-6
    assert relative_difference(solution.velocity / re, solve().velocity) < 1e-4


def test_the_alart_curnier_residual_can_be_the_stopping_test(petsc_options):
    petsc_options.set("petgran_solver", "primal_dual")
    petsc_options.set("petgran_residual", "alart_curnier")
    petsc_options.set("petgran_tol", 1e-5)
    stats = solve_creeping(silo()).statistics
    assert stats["stopping_residual_kind"] == "alart_curnier" and stats["alart_curnier_residual"] < 1e-5


def test_a_bingham_silo_converges_to_the_clarabel_velocity():
    """μ = 0, Bi = 0.95 (y_0 = Bi in place of μλ_N; the AC residual, FB is
    not defined): 30 iterations to AC < 1e-6 on this AMD EPYC, 1.2 s against
    the default's 13.5 s (bench/primal_dual/robustness.md)."""
    bingham = ("rheology.mu=0.0", "rheology.bi=0.95")
    ours = solve(*bingham)
    stats = ours.statistics
    assert stats["converged"] and stats["alart_curnier_residual"] < 1e-6
    assert stats["primal_dual_iterations"] <= ITERATION_BOUND
    clarabel = solve(*bingham, solver="interior_point", tol=1e-4)
    assert relative_difference(ours.velocity, clarabel.velocity) < 1e-3


def test_friction_and_cohesion_converge_to_the_clarabel_velocity():
    """μ = 0.5, Bi = 0.2: the yield set K_μ plus the Bi disc as two cone
    pairs per point (measured: AC < 1e-6 in 33 iterations, 1.8 s; Clarabel
    13 s to AC 1e-3, 40 s to 1e-4, velocities 3.7e-3 and 4.2e-4 apart)."""
    ours = solve("rheology.bi=0.2", residual="alart_curnier")
    stats = ours.statistics
    assert stats["alart_curnier_residual"] < 1e-6 and stats["fixed_point_iterations"] <= ITERATION_BOUND
    clarabel = solve("rheology.bi=0.2", solver="interior_point", tol=1e-3, residual="alart_curnier")
    assert relative_difference(ours.velocity, clarabel.velocity) < 1e-2


def test_friction_and_cohesion_in_the_cadoux_form():
    """The same silo by Alg. 1 around the cohesive SOCQP (measured: AC < 1e-2
    in 9 fixed-point iterations, 13 s, 1.5e-2 from the Coulomb form's
    velocity; linear below: AC 9.6e-5 after 51)."""
    cadoux = solve("rheology.bi=0.2", form="cadoux", tol=1e-2, residual="alart_curnier")
    assert cadoux.statistics["primal_dual_form"] == "cadoux" and cadoux.statistics["fixed_point_iterations"] <= 15
    assert cadoux.statistics["alart_curnier_residual"] < 1e-2
    coulomb = solve("rheology.bi=0.2", residual="alart_curnier")
    assert relative_difference(cadoux.velocity, coulomb.velocity) < 5e-2


def test_one_law_at_every_point():
    """Coulomb's or Bingham's at each point, or friction and cohesion at
    every point; a mixture of cohesive and cohesionless points, or a point
    with neither (Newtonian), is refused."""
    def law(mu, bi):
        return types.SimpleNamespace(mu=np.array(mu), bi=np.array(bi), comm=MPI.COMM_SELF)
    assert accepts(law([0.5, 0.5], [0.0, 0.0])) and accepts(law([0.0, 0.0], [0.3, 0.3]))
    assert accepts(law([0.5, 0.0], [0.0, 0.3])) and accepts(law([0.5, 0.5], [0.3, 0.3]))
    assert not accepts(law([0.5, 0.5], [0.0, 0.3])) and not accepts(law([0.5, 0.0], [0.0, 0.0]))


def test_the_cadoux_form_refuses_frictionless_points_with_the_remedy(petsc_options):
    petsc_options.set("petgran_solver", "primal_dual")
    petsc_options.set("petgran_pd_form", "cadoux")
    petsc_options.set("petgran_residual", "alart_curnier")
    with pytest.raises(InputError, match="cadoux needs mu > 0.*coulomb"):
        solve_creeping(silo("rheology.mu=0.0", "rheology.bi=0.5"))


def test_bad_options_are_refused(petsc_options):
    petsc_options.set("petgran_solver", "primal_dual")
    petsc_options.set("petgran_pd_boundary_fraction", 1.5)
    with pytest.raises(InputError, match="boundary_fraction"):
        solve_creeping(silo())


def test_an_exhausted_budget_says_how_far_it_got(petsc_options):
    petsc_options.set("petgran_solver", "primal_dual")
    petsc_options.set("petgran_tol", 1e-6)
    petsc_options.set("petgran_max_it", 5)
    with pytest.raises(ConvergenceError, match="primal-dual interior point did not converge.*after 5 iterations"):
        solve_creeping(silo())
