"""The viscosity η = |D(u)| of the Bagnold scene (§6.1.3), by a fixed point on creeping solves.

The paper replaces 1/Re by η(x) = |D(u)(x)| to obtain the 3/2 power of the
Bagnold profile, and solves by a fixed point on η ("a dozen or so of
iterations").  Each iteration is a creeping solve (§4) with A assembled for
the current η at A's quadrature points, followed by

    η ← (1 − ω) η + ω |D(u)|,    ω = viscosity.relaxation (0.5).

The plain update (ω = 1) does not converge: in a sheared layer equilibrium
fixes η u' = s(1 − y), so |D(u)| = u'/2 = s(1 − y)/(2η) and η ↦ s(1 − y)/(2η)
is a 2-cycle.  With ω = 1/2 the update is Heron's iteration for
η = √(s(1 − y)/2): quadratic once close, halving the error at worst.  The
first iterate is η = 1/Re, the constant-viscosity solution.  The fixed point
stops when ‖u_k − u_{k−1}‖∞ ≤ tol ‖u_k‖∞ (a velocity change, since the
velocity is what is measured), and after its first solve when that one
does not flow, ‖u‖∞ ≤ rigid ‖A⁻¹l‖∞ (A⁻¹l: the same load without any
stress, at η = 1/Re; rigid = 1e-3 by default): u = 0 then solves the problem
whatever η, and iterating would only amplify the solver's noise as η → 0.
Near arctan μ that noise is what decides: at FB < 1e-4 on the h = 1/8 layer
the first solve moves at 6e-4 of ‖A⁻¹l‖∞ at tan α = 0.98μ (at rest), at
1.7e-2 at 1.02μ (flowing); bench/bagnold/bagnold.md.  H and k do not
depend on η; A (each rank's cells, :func:`.creeping.distribute_case`), the
lifted load and the factorisation are rebuilt at every iteration.
"""
import dataclasses
import time

import numpy as np
from petsc4py import PETSc

from ..errors import ConvergenceError
from ..fem import dirichlet
from ..fem.assembly import viscous_form
from ..fem.postprocess import strain_rate_norm
from ..linalg.delassus import solve, velocity_solver
from ..rheology import kernels
from ..solvers.cadoux import labelled
from .creeping import CreepingProblem, CreepingSolution, distribute_case

HISTORY_COLUMNS = ("iteration", "velocity_change", "max_velocity", "delassus_products",
                   "fixed_point_iterations", "stopping_residual", "seconds")


def _cell_means(basis, eta):
    """Each cell's mean of η, given at the quadrature points of ``basis``."""
    return (eta * basis.dx).sum(axis=1) / basis.dx.sum(axis=1)


def _point_scale(disc, eta, numbering):
    """2η at the constraint points (the law's metric, η_r = 2/Re elsewhere):
    each cell's mean η, or the domain's mean of the cells' for continuous stresses."""
    means = _cell_means(disc.basis, eta)
    if disc.point_elements is None:
        mean = numbering.reduce(float(means.sum()), "sum") / numbering.global_cells
        return np.full(disc.n_points, 2.0 * mean)
    return 2.0 * means[disc.point_elements]


def _free_speed(system):
    """‖A⁻¹l‖∞: the speed of the load without any stress."""
    ksp = velocity_solver(system.A, ghosts=system.ghosts)
    u = system.A.createVecs()[0]
    try:
        solve(ksp, system.l, u)
        return u.norm(PETSc.NormType.INFINITY)
    finally:
        ksp.destroy(), u.destroy()


def _with_viscosity(disc, numbering, system, eta, bulk):
    """disc and the system with A assembled for η (H and k do not change)."""
    disc = dataclasses.replace(disc, A=viscous_form(disc.basis, eta, bulk))
    dofs, _, owned = system.dirichlet
    A = dirichlet.eliminated_matrix(disc.A, dofs, owned)
    l = dirichlet.lifted(disc.A, disc.l, *system.dirichlet)
    rebuilt = dataclasses.replace(system, A=numbering.matrix(A, "velocity", "velocity"),
                                  l=numbering.assemble_vector("velocity", l))
    system.A.destroy(), system.l.destroy()
    return disc, rebuilt


def solve_rate_viscosity(case, comm=None):
    """Solve the creeping ``case`` with η = |D(u)| by the fixed point above;
    the statistics are the last solve's, with the fixed point's history, and
    count every iteration's Delassus products."""
    kernels.compile_all()
    control, rheology = case["viscosity"], case["rheology"]
    start = time.perf_counter()
    parts = {}
    disc, numbering, system = distribute_case(case, comm, parts)
    timings = {"assembly": time.perf_counter() - start, "assembly_parts": parts, "setup": 0.0, "solve": 0.0}
    basis, omega = disc.basis, control["relaxation"]
    eta = np.full(basis.dx.shape, 1.0 / rheology["re"])
    velocity, stress, history, products = None, None, [], 0
    try:
        free_speed = _free_speed(system)
        for iteration in range(1, control["max_it"] + 1):
            began = time.perf_counter()
            if iteration > 1:
                disc, system = _with_viscosity(disc, numbering, system, eta, rheology["bulk"])
            problem = CreepingProblem(disc, system, rheology, comm, scale=_point_scale(disc, eta, numbering),
                                      numbering=numbering)
            try:
                new, stress, strain, statistics = problem.solve(lam0=stress)
            finally:
                problem.destroy()
            timings["setup"] += problem.setup_seconds
            timings["solve"] += statistics.pop("seconds")
            products += statistics["delassus_products"] + problem.setup_products
            top = numbering.reduce(float(np.abs(new).max()), "max")
            change = (numbering.reduce(float(np.abs(new - velocity).max()), "max") / top
                      if velocity is not None and top > 0 else np.inf)
            velocity = new
            history.append((iteration, change, top, statistics["delassus_products"] + problem.setup_products,
                            statistics["fixed_point_iterations"], statistics["stopping_residual"],
                            time.perf_counter() - began))
            rigid = iteration == 1 and top <= control["rigid"] * free_speed
            if rigid or change <= control["tol"]:
                break
            eta = (1.0 - omega) * eta + omega * strain_rate_norm(basis, velocity)
        else:
            raise ConvergenceError(f"viscosity fixed point: the velocity still changes by {change:.2e} "
                                   f"(viscosity.tol = {control['tol']:g}) after {control['max_it']} iterations")
    finally:
        system.destroy()
    statistics.update(delassus_products=products, viscosity_iterations=len(history),
                      viscosity_stop="no flow" if rigid else "velocity change",
                      viscosity_history=labelled(history, HISTORY_COLUMNS))
    return CreepingSolution(disc=disc, velocity=velocity, stress=stress, strain=strain, statistics=statistics,
                            timings=timings, cell_fields={"viscosity": _cell_means(basis, eta)}, numbering=numbering)
