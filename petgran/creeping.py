"""Creeping-flow driver (§4): case → discretisation → PETSc → fixed point → fields.

The dual problem (36) is solved for λ; the velocity is then recovered as
u = A⁻¹(Hᵀλ + l) (35a).
"""
import time
from dataclasses import dataclass

import numpy as np
from petsc4py import PETSc

from . import discretisation as fem
from . import kernels
from . import mesh as meshes
from . import options
from .algebra import Layout
from .delassus import delassus_operator, solve, velocity_solver
from .errors import InputError
from .fixed_point import solve_dual
from .inner import inner_solver
from .interior_point import solve_primal
from .law import Law


@dataclass
class CreepingSolution:
    disc: fem.Discretisation
    velocity: np.ndarray      # dof vector, scikit-fem numbering (every rank)
    stress: np.ndarray        # (n_Q, s) λ at the constraint points
    strain: np.ndarray        # (n_Q, s) γ (weighted strain rate)
    statistics: dict
    timings: dict


def _stress_scale(rheology):
    """η_r = 2/Re, the viscous stress of a unit strain rate (law.py)."""
    return 2.0 / rheology["re"]


SOLVERS = ("projected_gradient", "interior_point")


def discretise_case(case):
    """The mesh and discretisation of ``case`` and its system (A, H, l, k)
    with the Dirichlet values eliminated."""
    rheo = case["rheology"]
    disc = fem.discretise(meshes.build(case["mesh"]), case["discretisation"]["element"], re=rheo["re"],
                          bulk=rheo["bulk"], gravity=case["forcing"]["gravity"], boundaries=case["boundary"])
    return disc, fem.eliminate_dirichlet(disc)


def solve_creeping(case, comm=None):
    """Discretise and solve ``case``; the solver is ``-petgran_solver``:
    ``projected_gradient`` (the dual fixed point with the TAO inner solver,
    default) or ``interior_point`` (the primal Alg. 3 with Clarabel)."""
    comm = comm or PETSc.COMM_WORLD
    kernels.compile_all()       # outside the timings: 0.3 s from numba's cache, 1.5 s without
    timings, start = {}, time.perf_counter()
    rheo = case["rheology"]
    disc, system = discretise_case(case)
    timings["assembly"] = time.perf_counter() - start
    solver = options.get_choice("petgran_", "solver", SOLVERS[0], SOLVERS, "creeping-flow solver")
    if solver == "interior_point":
        if comm.getSize() > 1:
            raise InputError("the interior-point baseline (Clarabel) runs on one rank only")
        return _interior_point(disc, system, rheo, timings)
    return _projected_gradient(disc, system, rheo, timings, comm)


def _interior_point(disc, system, rheo, timings):
    A, H, l, k = system
    law = Law(rheo["mu"], rheo["bi"], disc.point_weights, _stress_scale(rheo), PETSc.COMM_SELF)
    start = time.perf_counter()
    stats, u, lam, gamma = solve_primal(A, H, l, k, law, rheo["mu"], rheo["bi"])
    timings["setup"], timings["solve"] = 0.0, time.perf_counter() - start
    statistics = _statistics(stats, law, lam.ravel(), gamma)
    statistics.update(solver="interior_point", interior_point_iterations=stats.inner_iterations,
                      delassus_products=0, ranks=1)
    return CreepingSolution(disc=disc, velocity=u, stress=lam, strain=gamma.reshape(lam.shape),
                            statistics=statistics, timings=timings)


def _statistics(stats, law, lam, gamma):
    return {
        "converged": stats.converged,
        "fixed_point_iterations": stats.iterations,
        "inner_iterations": stats.inner_iterations,
        "stopping_residual": stats.residual,
        "stopping_residual_kind": stats.residual_kind,
        "alart_curnier_residual": law.alart_curnier(lam, gamma),
        "de_saxce_residual": law.de_saxce(lam, gamma),
        "fischer_burmeister_residual": law.fischer_burmeister(lam, gamma),
        "history": stats.history,
        "fold_history": stats.fold_history,
    }


def _projected_gradient(disc, system, rheo, timings, comm):
    A, H, l, k = system
    start = time.perf_counter()
    d = disc.dim
    layout = Layout.build(disc.basis.doflocs[:, ::d].T, disc.point_coords, disc.stress_size, comm)
    A_p, H_p = layout.matrix(A, "velocity", "velocity"), layout.matrix(H, "stress", "velocity")
    l_p, k_p = layout.vector(l, "velocity"), layout.vector(k, "stress")
    ksp = velocity_solver(A_p)
    W, delassus = delassus_operator(H_p, ksp)
    law = Law(rheo["mu"], rheo["bi"], layout.local_points(disc.point_weights),
              _stress_scale(rheo), comm)
    tao, inner = inner_solver(W, law, comm)
    timings["setup"] = time.perf_counter() - start

    start = time.perf_counter()
    u = A_p.createVecs()[0]
    ksp_its = solve(ksp, l_p, u)                  # w = H A⁻¹ l + k  (36)
    w = k_p.duplicate()
    H_p.mult(u, w)
    w.axpy(1.0, k_p)
    lam = w.duplicate()
    lam.set(0.0)
    stats, gamma = solve_dual(W, w, lam, law, tao, inner)
    rhs = l_p.duplicate()
    H_p.multTranspose(lam, rhs)
    rhs.axpy(1.0, l_p)
    ksp_its += solve(ksp, rhs, u)                 # u = A⁻¹(Hᵀλ + l)  (35a)
    timings["solve"] = time.perf_counter() - start

    statistics = _statistics(stats, law, lam, gamma)
    statistics.update(solver="projected_gradient", inner_method=inner.method,
                      inner_fold_method=inner.fold_method if inner.fold_iterations is not None else None,
                      inner_fold_iterations=inner.fold_iterations, inner_fold_reason=inner.fold_reason,
                      delassus_products=delassus.products,
                      ksp_iterations=ksp_its + delassus.ksp_iterations,
                      ksp_type=ksp.getType(), pc_type=ksp.getPC().getType(), ranks=comm.getSize())
    s = disc.stress_size
    solution = CreepingSolution(disc=disc, velocity=layout.gather(u, "velocity"),
                                stress=layout.gather(lam, "stress").reshape(-1, s),
                                strain=layout.gather(gamma, "stress").reshape(-1, s),
                                statistics=statistics, timings=timings)
    for obj in (tao, W, ksp, A_p, H_p, l_p, k_p, u, w, lam, gamma, rhs):
        obj.destroy()
    return solution
