"""Under ``mpiexec -n 2``: the distributed solve gives the serial result to
solver tolerance (DESIGN.md, parallel model), on every rank.

Run with
``mpiexec -n 2 .venv/bin/python -m pytest -q -m mpi -p no:cacheprovider tests``.
"""
import json

import numpy as np
import pytest
from mpi4py import MPI
from petsc4py import PETSc

from conftest import CASES, OptionsGuard, poiseuille
from petgran.errors import ConvergenceError
from petgran.fem import postprocess
from petgran.io import case as cases
from petgran.linalg.partition import distribute
from petgran.problems.creeping import build_mesh, solve_creeping

WORLD = PETSc.COMM_WORLD
pytestmark = [pytest.mark.mpi,
              pytest.mark.skipif(WORLD.getSize() < 2, reason="needs mpiexec -n 2")]
SOLVER_TOLERANCE = 1e-6


def all_ranks_agree(flag):
    return WORLD.tompi4py().allreduce(bool(flag), op=MPI.LAND)


def vertex_velocity(solution):
    """The velocity at every vertex of the whole mesh, in its order, on every rank."""
    local = postprocess.vertex_velocity(solution.disc, solution.velocity)
    return solution.numbering.in_global_order(local, "vertices")


def relative_difference(parallel, serial):
    """Of the vertex velocities of two solutions."""
    u, v = vertex_velocity(parallel), vertex_velocity(serial)
    return np.abs(u - v).max() / np.abs(v).max()


def parallel_and_serial(case_file):
    """The shipped case ``case_file`` solved on every rank together, then on this rank alone."""
    case = cases.load(CASES / case_file, [])
    return case, solve_creeping(case, comm=WORLD), solve_creeping(case, comm=PETSc.COMM_SELF)


@pytest.mark.parametrize("element, overrides, h", [
    ("P2-P1d", ("rheology.bi=0.3",), 1 / 8),
    ("P2-P1d", ("rheology.bi=0.5", "mesh.jitter=0.2"), 1 / 4),   # no mesh line on the yield surfaces
    ("P1-P1", ("rheology.bi=0.3",), 1 / 8),   # continuous stresses: points at the vertices
])
def test_parallel_velocity_is_the_serial_one(element, overrides, h):
    case = poiseuille(f'discretisation.element="{element}"', *overrides, h=h)
    guard = OptionsGuard()
    parallel = solve_creeping(case, comm=WORLD)
    guard.restore()                  # each solve with petgran's own defaults for its communicator
    serial = solve_creeping(case, comm=PETSc.COMM_SELF)
    assert parallel.statistics["ranks"] == WORLD.getSize()
    assert serial.statistics["ranks"] == 1
    assert parallel.statistics["converged"] and serial.statistics["converged"]
    assert parallel.statistics["alart_curnier_residual"] < SOLVER_TOLERANCE
    assert relative_difference(parallel, serial) <= SOLVER_TOLERANCE


def test_each_rank_holds_its_part_of_the_mesh_and_of_the_system():
    """Distributed data structures: a rank's cells, dofs and points are its
    share of the whole, the shares add up, and only the interface is shared."""
    solution = solve_creeping(poiseuille("rheology.bi=0.3", h=1 / 16), comm=WORLD)
    numbering, disc, mpi = solution.numbering, solution.disc, WORLD.tompi4py()
    cells, dofs, points = disc.mesh.t.shape[1], disc.basis.N, disc.n_points
    assert mpi.allreduce(cells) == numbering.global_cells
    assert all_ranks_agree(cells < 0.6 * numbering.global_cells)
    assert all_ranks_agree(dofs < 0.6 * numbering.sizes("velocity")[1])
    owned = numbering.sizes("velocity")[0]
    assert mpi.allreduce(owned) == numbering.sizes("velocity")[1]
    assert all_ranks_agree(owned <= dofs < 1.1 * owned)       # the ghosts: the interface only
    assert mpi.allreduce(points) == numbering.sizes("points")[1]   # P1d points with their cells
    assert solution.velocity.shape == (dofs,) and solution.stress.shape == (points, disc.stress_size)


def test_the_partition_is_the_same_on_every_distribution():
    """PT-Scotch with one thread (petgran/__init__.py): with its threads three
    distributions of one mesh gave three partitions, and a restart refused
    its own checkpoint."""
    case = cases.load(CASES / "silo_creeping.toml", ["mesh.vertices=2000"])
    partitions = []
    for _ in range(3):
        dmesh = distribute(build_mesh(case) if WORLD.getRank() == 0 else None, WORLD)
        partitions.append(dmesh.cell_ids.copy())
        dmesh.destroy()
    assert all_ranks_agree(all(np.array_equal(p, partitions[0]) for p in partitions))


def test_the_subdomain_solver_is_a_direct_solve_on_each_ranks_part():
    """The multi-rank velocity solver (petgran/linalg/subdomains.py): A⁻¹b to
    rounding; its interface is the dofs two ranks' cells share, and each
    rank factors its own part (with that interface), not the whole A; an
    indefinite A stops every rank with the reason."""
    from petgran.linalg.subdomains import subdomain_inverse
    from petgran.problems.creeping import distribute_case
    case = cases.load(CASES / "silo_creeping.toml", ["mesh.vertices=2000"])
    _, numbering, system = distribute_case(case, WORLD)
    A, mpi = system.A, WORLD.tompi4py()
    inverse = subdomain_inverse(A, system.ghosts)
    context = inverse.getPythonContext()
    x, b = A.createVecs()
    x.setRandom()
    A.mult(x, b)
    y = x.duplicate()
    inverse.mult(b, y)
    y.axpy(-1.0, x)
    assert y.norm(PETSc.NormType.INFINITY) < 1e-10 * x.norm(PETSc.NormType.INFINITY)
    shared = np.unique(np.concatenate(mpi.allgather(system.ghosts)))
    assert context.interface_size == len(shared) > 0
    n = numbering.sizes("velocity")[1]
    assert all_ranks_agree(context.factor.n < 0.6 * n)
    assert mpi.allreduce(len(context.interior)) + context.interface_size == n
    A.shift(-2.0 * A.getDiagonal().max()[1])       # indefinite: every rank's factor fails, none waits
    with pytest.raises(ConvergenceError, match="not positive definite"):
        subdomain_inverse(A, system.ghosts)
    for obj in (inverse, x, b, y):
        obj.destroy()
    system.destroy()


def test_past_the_largest_interface_the_default_is_mumps(monkeypatch):
    """An interface past subdomains.MAX_INTERFACE (here 10 dofs) is not made
    dense: the two-rank default falls back to MUMPS, the same velocity."""
    from petgran.linalg import subdomains
    case = poiseuille("rheology.bi=0.3", h=1 / 8)
    serial = solve_creeping(case, comm=PETSc.COMM_SELF)
    monkeypatch.setattr(subdomains, "MAX_INTERFACE", 10)
    parallel = solve_creeping(case, comm=WORLD)
    assert parallel.statistics["pc_type"] == "cholesky"
    assert relative_difference(parallel, serial) <= SOLVER_TOLERANCE


def test_run_case_writes_once_with_the_parallel_statistics(tmp_path):
    from petgran.run import run_case
    mpi = WORLD.tompi4py()
    out = mpi.bcast(str(tmp_path / "out") if mpi.rank == 0 else None)
    summary = run_case(poiseuille("rheology.bi=0.3", h=1 / 8), out)
    mpi.barrier()
    assert summary["solver"]["ranks"] == WORLD.getSize()
    assert summary["errors"]["linf"] < 0.02
    if mpi.rank == 0:
        written = json.loads((tmp_path / "out" / "summary.json").read_text())
        assert written["solver"]["ranks"] == WORLD.getSize()
        assert written["errors"]["linf"] == pytest.approx(summary["errors"]["linf"])


def test_serial_then_parallel_solve_in_one_process():
    case = poiseuille("rheology.bi=0.3", h=1 / 8)
    serial = solve_creeping(case, comm=PETSc.COMM_SELF)
    parallel = solve_creeping(case, comm=WORLD)
    assert relative_difference(parallel, serial) <= SOLVER_TOLERANCE


def test_parallel_silo_matches_serial(petsc_options):
    """The creeping silo (Mesh 1, μ = 0.5) under MPI: both runs reach the
    Fischer–Burmeister tolerance; their velocities differ by what that
    tolerance allows (the iterates differ with the point ordering)."""
    petsc_options.set("petgran_residual", "fischer_burmeister")
    petsc_options.set("petgran_tol", 1e-3)
    _, parallel, serial = parallel_and_serial("silo_creeping.toml")
    assert parallel.statistics["ranks"] == WORLD.getSize()
    assert parallel.statistics["fischer_burmeister_residual"] < 1e-3
    assert serial.statistics["fischer_burmeister_residual"] < 1e-3
    assert relative_difference(parallel, serial) < 1e-2


@pytest.mark.parametrize("choice", [{}, {"petgran_A_pc_type": "cholesky"}, {"petgran_A_pc_type": "redundant"},
                                    {"petgran_A_pc_type": "redundant", "petgran_A_redundant_pc_type": "lu"},
                                    {"petgran_A_ksp_type": "cg", "petgran_A_pc_type": "gamg"}])
def test_two_rank_velocity_solvers_from_the_command_line(choice):
    """The multi-rank default (CHOLMOD on each rank's subdomain, a dense
    interface), MUMPS's distributed Cholesky, CHOLMOD of the whole A on
    every rank, a user's inner LU (CHOLMOD has none: PETSc's) and CG + GAMG
    (the rigid-body modes its near-null space) all solve."""
    case = poiseuille("rheology.bi=0.3", h=1 / 8)
    serial = solve_creeping(case, comm=PETSc.COMM_SELF)
    guard = OptionsGuard()
    for name, value in choice.items():
        guard.set(name, value)
    parallel = solve_creeping(case, comm=WORLD)
    guard.restore()
    assert parallel.statistics["pc_type"] == choice.get("petgran_A_pc_type", "subdomain_cholesky")
    assert relative_difference(parallel, serial) <= SOLVER_TOLERANCE


@pytest.mark.parametrize("overrides, residual", [((), "fischer_burmeister"), (("rheology.bi=0.2",), "alart_curnier"),
                                                 (("discretisation.element=P2-P1",), "fischer_burmeister")])
def test_parallel_primal_dual_interior_point_is_the_serial_one(petsc_options, overrides, residual):
    """The primal-dual interior point on two ranks (MUMPS LU): the same
    iterates as on one up to rounding, so the same velocity;
    with cohesion too (measured: 34 iterations against 33); P2-P1 through
    the augmented system, its rows numbered rank by rank."""
    petsc_options.set("petgran_solver", "primal_dual")
    petsc_options.set("petgran_residual", residual)
    petsc_options.set("petgran_tol", 1e-4)
    case = cases.load(CASES / "silo_creeping.toml", list(overrides))
    parallel, serial = solve_creeping(case, comm=WORLD), solve_creeping(case, comm=PETSc.COMM_SELF)
    assert parallel.statistics["ranks"] == WORLD.getSize()
    assert parallel.statistics["primal_dual_system"] == serial.statistics["primal_dual_system"] == (
        "augmented" if "discretisation.element=P2-P1" in overrides else "reduced")
    assert parallel.statistics["stopping_residual"] < 1e-4
    assert abs(parallel.statistics["primal_dual_iterations"] - serial.statistics["primal_dual_iterations"]) <= 3
    assert relative_difference(parallel, serial) < 1e-4


def test_parallel_hand_over_to_the_cadoux_form_is_the_serial_one(petsc_options):
    """The default solver on a nearly rigid silo (μ = 1) at FB 1e-8: the
    first-order path stagnates and hands over to the Cadoux form (the default
    form at μ ≥ 0.9), on two ranks (MUMPS Cholesky) as on one (CHOLMOD):
    FB < 1e-8 in as many fixed-point iterations, the same velocity."""
    petsc_options.set("petgran_tol", 1e-8)
    case = cases.load(CASES / "silo_creeping.toml", ["rheology.mu=1.0"])
    parallel, serial = solve_creeping(case, comm=WORLD), solve_creeping(case, comm=PETSc.COMM_SELF)
    assert parallel.statistics["ranks"] == WORLD.getSize()
    for solution in (parallel, serial):
        assert solution.statistics["primal_dual_form"] == "cadoux"
        assert solution.statistics["handed_over"]["residual"] > 1e-8
    assert parallel.statistics["fischer_burmeister_residual"] < 1e-8
    assert abs(parallel.statistics["fixed_point_iterations"] - serial.statistics["fixed_point_iterations"]) <= 1
    assert relative_difference(parallel, serial) < 1e-5


def test_parallel_slab_poiseuille_in_3d_is_the_serial_one():
    """Tetrahedra under MPI: the 3D slab (P2-P1d) on two ranks gives the serial
    velocity to the solver tolerance and the same error against the closed form."""
    from petgran.fem import reference
    case, parallel, serial = parallel_and_serial("poiseuille_3d.toml")
    assert parallel.statistics["ranks"] == WORLD.getSize()
    assert relative_difference(parallel, serial) < 1e-4
    errors = [reference.errors("poiseuille", s.disc.basis, s.velocity, case, s.numbering.reduce)["linf"]
              for s in (parallel, serial)]
    assert errors[0] < 1e-2
    assert errors[0] == pytest.approx(errors[1], rel=1e-3)


def _by_location(disc, numbering, vec):
    """The values of a velocity Vec at the owned dofs of every rank, ordered
    by (component, x, y) of the dof: comparable across numberings."""
    basis, d = disc.basis, disc.dim
    component = np.empty(basis.N, dtype=int)
    for dofs in (basis.nodal_dofs, basis.facet_dofs, basis.interior_dofs):
        for c in range(d if dofs.size else 0):
            component[dofs[c]] = c
    owned = numbering.owned("velocity")
    rows = np.column_stack([component, np.round(basis.doflocs.T, 9), numbering.local_values(vec, "velocity")])[owned]
    rows = np.concatenate(numbering.comm.tompi4py().allgather(rows))
    return rows[np.lexsort(rows[:, d::-1].T)]


def test_feet_in_other_ranks_cells_give_the_serial_load():
    """The characteristics' load (§5.2) on a distributed silo, summed over the
    ranks, is the serial one: a swirl and a fall carry the feet several cells
    across the interface and out through the top, the outlet and the walls."""
    from petgran.fem.characteristics import Characteristics
    from petgran.problems.creeping import distribute_case
    case = cases.load(CASES / "silo_discharge.toml", ["mesh.h_max=1.0"])
    loads = []
    for comm in (WORLD, PETSc.COMM_SELF):
        disc, numbering, system = distribute_case(case, comm)
        scheme = Characteristics(disc.basis, numbering.domain_facets, comm.tompi4py())
        x, y = disc.basis.doflocs
        swirl = np.where(np.arange(disc.basis.N) % 2 == 0, -(y - 4.0), x - 4.0) - 2.0 * (np.arange(disc.basis.N) % 2)
        load = numbering.assemble_vector("velocity", scheme.load(swirl, 0.4))
        loads.append(_by_location(disc, numbering, load))
        load.destroy(), system.destroy()
    parallel, serial = loads
    np.testing.assert_array_equal(parallel[:, :3], serial[:, :3])
    assert np.abs(parallel[:, 3] - serial[:, 3]).max() <= 1e-12 * np.abs(serial[:, 3]).max()
