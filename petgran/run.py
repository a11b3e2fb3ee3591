"""Run a case: solve, measure against its reference, write the output contract."""
import sys

from petsc4py import PETSc

from . import discretisation as fem
from . import output, reference
from .creeping import solve_creeping


def run_case(case, out):
    """Solve ``case``, write ``out``/fields.xdmf, fields.h5, summary.json;
    returns the summary."""
    solution = solve_creeping(case)
    disc = solution.disc
    summary = {
        "case": case,
        "mesh": {"vertices": disc.mesh.p.shape[1], "cells": disc.mesh.t.shape[1],
                 "velocity_dofs": disc.basis.N, "constraint_points": disc.n_points},
        "solver": solution.statistics,
        "timings": solution.timings,
        "machine": output.machine(),
        "command_line": sys.argv,
    }
    if "reference" in case:
        summary["errors"] = reference.errors(case["reference"]["kind"], disc.basis,
                                             solution.velocity, case["rheology"])
    if PETSc.COMM_WORLD.getRank() == 0:
        vertex_stress = fem.vertex_stress(disc, solution.stress)
        output.write(out, disc.mesh, {"velocity": fem.vertex_velocity(disc, solution.velocity),
                                      "pressure": fem.pressure(vertex_stress),
                                      "stress": vertex_stress}, summary)
    return summary
