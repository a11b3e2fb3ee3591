"""The set-up-once problem object: many right-hand sides on one factorisation,
warm starts, and the homogeneity of the Drucker-Prager law (Bi = 0: if (λ, u)
solves the load l, (2λ, 2u) solves 2l)."""
import numpy as np
import pytest
from petsc4py import PETSc

from petgran.io import case as cases
from petgran.problems.creeping import CreepingProblem, distribute_case, dof_coordinates

from conftest import CASES, SILO


@pytest.fixture(scope="module")
def silo_problem():
    case = cases.load(SILO, ["mesh.vertices=300"])
    disc, numbering, system = distribute_case(case)
    problem = CreepingProblem(disc, system, case["rheology"], numbering=numbering)
    yield problem, system
    problem.destroy()
    system.destroy()


def test_one_set_up_solves_many_loads(silo_problem):
    problem, system = silo_problem
    assert not system.k.array.any()                # no Dirichlet lift: the load alone scales
    u1, _, _, first = problem.solve()
    doubled = system.l.copy()
    doubled.scale(2.0)
    u2, _, _, second = problem.solve(l=doubled)
    doubled.destroy()
    assert first["converged"] and second["converged"]
    assert first["delassus_products"] > 0 and second["delassus_products"] > 0
    scale = np.abs(u1).max()
    # both solved to FB < 1e-2: the velocities agree to that order, relative to the flow
    assert np.abs(u2 - 2 * u1).max() < 0.05 * 2 * scale
    # (λ is not unique where the flow is rigid: W = H A⁻¹ Hᵀ is rank-deficient)


def test_a_solved_start_ends_at_once(silo_problem):
    problem, _ = silo_problem
    u, lam, _, first = problem.solve()
    again_u, _, _, again = problem.solve(lam0=lam)
    assert again["converged"] and again["fixed_point_iterations"] == 0
    assert again["delassus_products"] == 1        # W λ0 for the residual, nothing else
    assert np.allclose(again_u, u, rtol=0, atol=1e-12 * np.abs(u).max())
    assert first["stopping_test"] == again["stopping_test"]


@pytest.mark.parametrize("case_file, overrides, modes", [(SILO, ["mesh.vertices=300"], 3),
                                                         (CASES / "poiseuille_3d.toml", ["mesh.h=0.5"], 6)])
def test_the_rigid_body_modes_have_no_strain_rate(case_file, overrides, modes):
    """The AMGs' near-null space (translations and rotations built from the dofs'
    coordinates in the global numbering): γ = H u vanishes on each, so the
    numbering's components are the scikit-fem basis's."""
    case = cases.load(case_file, overrides)
    disc, numbering, system = distribute_case(case)
    coordinates = dof_coordinates(disc, numbering)
    space = PETSc.NullSpace().createRigidBody(coordinates)
    vectors = space.getVecs()
    assert len(vectors) == modes
    for vec in vectors:
        u = numbering.local_values(vec, "velocity")
        assert np.abs(u).max() > 0                  # (orthonormalised: small entries)
        assert np.abs(disc.H @ u).max() <= 1e-12 * abs(disc.H).max() * np.abs(u).max()
    dilation = numbering.local_values(coordinates, "velocity")       # u = x: strained everywhere
    assert np.abs(disc.H @ dilation).max() > 0.1 * abs(disc.H).max()
    space.destroy(), coordinates.destroy(), system.destroy()
