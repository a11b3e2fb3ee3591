"""Run a case: solve, measure against its reference, write the output contract."""
import sys

from petsc4py import PETSc

from .errors import ConvergenceError
from .fem import postprocess, reference
from .io import output
from .problems.creeping import solve_creeping


def _summary(case, **parts):
    return {"case": case, **parts, "machine": output.machine(), "command_line": sys.argv}


def run_case(case, out):
    """Solve ``case``, write ``out``/fields.xdmf, fields.h5, summary.json;
    returns the summary.  A solve that does not converge leaves ``out``
    with its summary alone (``converged: false``) and raises."""
    rank = PETSc.COMM_WORLD.getRank()
    try:
        solution = solve_creeping(case)
    except ConvergenceError as err:
        if rank == 0:
            output.write_failure(out, _summary(case, solver={"converged": False, "error": str(err)}))
        raise
    disc = solution.disc
    summary = _summary(case, mesh={"vertices": disc.mesh.p.shape[1], "cells": disc.mesh.t.shape[1],
                                   "velocity_dofs": disc.basis.N, "constraint_points": disc.n_points},
                       solver=solution.statistics, timings=solution.timings)
    if "reference" in case:
        summary["errors"] = reference.errors(case["reference"]["kind"], disc.basis, solution.velocity,
                                             case["rheology"])
    if rank == 0:
        point_data, cell_data = postprocess.stress_fields(disc, solution.stress)
        point_data["velocity"] = postprocess.vertex_velocity(disc, solution.velocity)
        output.write(out, disc.mesh, point_data, cell_data, summary)
    return summary
