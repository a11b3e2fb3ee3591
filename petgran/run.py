"""Run a case: solve (creeping) or time-step it (inertial), measure, write the output contract."""
import math
import resource
import sys
import time

import numpy as np
from petsc4py import PETSc

from .errors import ConvergenceError, InputError
from .fem import postprocess, reference
from .io import checkpoint, output
from .problems.creeping import solve_creeping
from .problems.inertial import STEP_COLUMNS, InertialProblem, State, steady
from .problems.viscosity import solve_rate_viscosity


def _summary(case, **parts):
    return {"case": case, **parts, "machine": output.machine(), "command_line": sys.argv}


def run_case(case, out):
    """Solve ``case``, write ``out``/fields.xdmf, fields.h5, summary.json;
    returns the summary.  A solve that does not converge leaves ``out``
    with its summary alone (``converged: false``) and raises."""
    rank = PETSc.COMM_WORLD.getRank()
    output.check_writer(PETSc.COMM_WORLD.tompi4py())
    try:
        rate_viscosity = case.get("viscosity", {}).get("law") == "strain_rate"
        solution = solve_rate_viscosity(case) if rate_viscosity else solve_creeping(case)
    except ConvergenceError as err:
        if rank == 0:
            output.write_failure(out, _summary(case, solver={"converged": False, "error": str(err)}))
        raise
    disc, numbering = solution.disc, solution.numbering
    reduce = numbering.reduce
    summary = _summary(case, mesh=_mesh_sizes(numbering), solver=solution.statistics, timings=solution.timings)
    if "reference" in case:
        summary["errors"] = reference.errors(case["reference"]["kind"], disc.basis, solution.velocity, case, reduce)
    if "report" in case:
        summary.update(_report(case, solution, reduce))
    point_data, cell_data = _fields(disc, solution.velocity, solution.stress)
    cell_data.update(solution.cell_fields)
    summary["memory"] = {"peak_mb_per_rank": PETSc.COMM_WORLD.tompi4py().allgather(
        resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)}   # (Linux: kB)
    fields, center = _blocks(numbering, point_data, cell_data)
    output.write_blocks(out, numbering.comm.tompi4py(), {**_mesh_blocks(numbering, disc), **fields}, center, summary)
    return summary


def _mesh_sizes(numbering):
    """The whole mesh's sizes."""
    return {"vertices": numbering.global_vertices, "cells": numbering.global_cells,
            "velocity_dofs": numbering.sizes("velocity")[1], "constraint_points": numbering.sizes("points")[1]}


def _mesh_blocks(numbering, disc):
    """This rank's blocks of the whole mesh's points and cells (every rank
    writes its block of each dataset, in the whole mesh's order)."""
    blocks = {"points": numbering.file_block(disc.mesh.p.T, "vertices")}
    start, cells, shape = numbering.file_block(numbering.vertex_ids[disc.mesh.t.T], "cells")
    blocks["cells"] = (start, np.rint(cells).astype(np.int64), shape)
    return blocks


def _blocks(numbering, point_data, cell_data):
    """This rank's block of each vertex and cell field, and their centres."""
    blocks = {name: numbering.file_block(v, "vertices") for name, v in point_data.items()}
    blocks.update({name: numbering.file_block(v, "cells") for name, v in cell_data.items()})
    return blocks, {**{name: "Node" for name in point_data}, **{name: "Cell" for name in cell_data}}


def _boundary_reaction(solution, name, reduce):
    """postprocess.boundary_reaction over the ranks: the residual summed over
    the ranks' cells, each dof counted by its owner, the boundary's dofs
    marked by any rank holding one of its facets."""
    disc, numbering = solution.disc, solution.numbering
    def summed(values):            # over the ranks, read back at this rank's dofs
        return numbering.local_values(numbering.assemble_vector("velocity", values), "velocity")
    residual = summed(postprocess.momentum_residual(disc, solution.velocity, solution.stress))
    residual *= numbering.owned("velocity")
    marks = postprocess.boundary_components(disc, name)
    return np.array([-reduce(float((summed(m) > 0) @ residual), "sum") for m in marks])


def _report(case, solution, reduce):
    """[report]: per boundary the force of the grains on it, from the
    stresses and from the momentum balance, and the flux ∫ u·n out of it."""
    disc, u, lam, numbering = solution.disc, solution.velocity, solution.stress, solution.numbering
    report = case["report"]
    rheo = case["rheology"]
    vertex_sum = numbering.vertex_sum
    forces = {name: {"from_stress": [reduce(float(f), "sum") for f in postprocess.boundary_force(
                         disc, u, lam, name, 1.0 / rheo["re"], rheo["bulk"], vertex_sum)],
                     "from_balance": _boundary_reaction(solution, name, reduce).tolist()}
              for name in report.get("forces", [])}
    fluxes = {name: reduce(float(postprocess.flux_functional(disc, name) @ u), "sum")
              for name in report.get("fluxes", [])}
    return {"forces": forces, "fluxes": fluxes}


def _fields(disc, velocity, stress):
    point_data, cell_data = postprocess.stress_fields(disc, stress)
    point_data["velocity"] = postprocess.vertex_velocity(disc, velocity)
    return point_data, cell_data


def _step_table(history):
    return {name: [row[i] for row in history] for i, name in enumerate(STEP_COLUMNS)}


def _discharge(history, window_steps):
    """Q̃ as the mean over the last window of steps (the rate fluctuates), its
    standard deviation there, and the last step's value."""
    rates = [row[2] for row in history[-window_steps:]]
    return {"discharge": float(np.mean(rates)), "discharge_std": float(np.std(rates)),
            "discharge_last_step": history[-1][2]}


def _steady_cost(history, window_steps):
    """Mean and max Delassus products and seconds per step over the last window."""
    last = history[-window_steps:]
    products = [row[3] for row in last]
    seconds = [row[6] for row in last]
    return {"steps": len(last), "mean_delassus_products": float(np.mean(products)),
            "max_delassus_products": int(max(products)), "mean_seconds": float(np.mean(seconds)),
            "max_seconds": float(max(seconds))}


def run_transient(case, out, quiet=False, restart=False):
    """Time-step a case with a ``[time]`` table until its discharge rate is
    steady or its final time (§5); checkpoints beside ``out`` allow
    ``restart``.  Writes the final fields, the time series and the summary;
    returns the summary."""
    comm = PETSc.COMM_WORLD.tompi4py()
    rank = comm.rank
    output.check_writer(comm)
    control = case["time"]
    work = checkpoint.work_directory(out)
    refused = None
    if rank == 0:                                 # rank 0 owns the files; every rank hears a refusal
        try:
            checkpoint.start(work, case, restart, comm.size)
        except InputError as err:
            refused = str(err)
    refused = comm.bcast(refused)
    if refused:
        raise InputError(refused)
    start = time.perf_counter()
    inertial = InertialProblem(case)
    disc, numbering, dt = inertial.disc, inertial.numbering, inertial.dt
    state, history = inertial.initial_state(), []
    steps = int(math.ceil(control["final_time"] / dt - 1e-9))
    window_steps = max(1, int(round(control["steady_window"] / dt)))
    ended = "final time"
    try:
        if restart:
            step, t, velocity, stress, strain, history = checkpoint.load(work, numbering.cell_ids, comm)
            state = State(step, t, velocity, stress, strain)
        while state.step < steps:
            began = time.perf_counter()
            state, stats = inertial.step(state)
            rate = inertial.discharge(state.velocity)
            history.append((state.step, state.time, rate, stats["delassus_products"],
                            stats["fixed_point_iterations"], stats["stopping_residual"], time.perf_counter() - began))
            if rank == 0 and not quiet:
                mean = np.mean([row[6] for row in history[-window_steps:]])
                print(f"step {state.step:5d}  t {state.time:8.3f}  Q {rate:.5f}  products "
                      f"{stats['delassus_products']:4d}  residual {stats['stopping_residual']:.1e}  "
                      f"{history[-1][6]:.2f} s/step  ETA {mean * (steps - state.step):.0f} s", flush=True)
            if state.step % control["output_every"] == 0:
                fields, center = _blocks(numbering, *_fields(disc, state.velocity, state.stress))
                checkpoint.save_snapshot(work, rank, state.step, state.time,
                                         {name: (*block, center[name]) for name, block in fields.items()})
            if state.step % control["checkpoint_every"] == 0:
                checkpoint.save(work, case, state, history, numbering.cell_ids, comm)
            done = steady([row[1] for row in history], [row[2] for row in history], control["steady_window"],
                          control["steady_tol"]) if rank == 0 else None
            if comm.bcast(done):                  # (rank 0's history decides for all)
                ended = "steady discharge"
                break
    except ConvergenceError as err:
        if rank == 0:
            output.write_failure(out, _summary(case, solver={"converged": False, "error": str(err)},
                                               steps=_step_table(history)))
        raise
    finally:
        inertial.destroy()
    summary = _summary(case, mesh=_mesh_sizes(numbering),
                       solver={"converged": True, "stopping_test": inertial.problem.test.describe(),
                               "ranks": comm.size},
                       time={"ended": ended, "steps": state.step, "time": state.time,
                             **_discharge(history, window_steps),
                             "cost_at_the_end": _steady_cost(history, window_steps)},
                       steps=_step_table(history),
                       timings={"assembly": inertial.assembly_seconds, "setup": inertial.problem.setup_seconds,
                                "run": time.perf_counter() - start})
    fields, center = _blocks(numbering, *_fields(disc, state.velocity, state.stress))
    series = [(t, {name: block[:3] for name, block in saved.items()}, {name: block[3] for name, block in saved.items()})
              for t, saved in checkpoint.snapshots(work, rank, state.step)]
    if not series or series[-1][0] < state.time:
        series.append((state.time, fields, center))
    output.write_blocks(out, comm, {**_mesh_blocks(numbering, disc), **fields}, center, summary, series=series)
    if rank == 0:
        checkpoint.finish(work)
    return summary
