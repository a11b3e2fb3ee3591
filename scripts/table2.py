"""Table 2 and Fig. 15 of the paper (§6.4) on the creeping silo: time to a
Fischer–Burmeister tolerance per mesh and solver, beside the paper's figures.

    python scripts/table2.py --out bench [--quick] [--tol 1e-2] [--ref-tol 1e-4] [--meshes 1 2] [--append]
                             [--default-tols 5e-3] [--set rheology.mu=0.1 ...]

Writes OUT/table2.md, OUT/table2.json, OUT/fig15.png (FB residual against
wall time) and OUT/work_precision.png (velocity error against wall time,
each solver at the tolerances --sweep).  Velocity errors are against the
--ref-solver (interior point by default: an independent method) at
--ref-tol, stagnation test off (``--ref-solver none``: no error column;
``--ref-cache DIR``: the reference is computed once and kept in DIR, for
meshes whose reference takes longer than the table); every solver
runs in the same process, one after the other, on the same machine; the
default solver also runs under ``mpiexec -n 2`` for the parallel speed-up.
``--set`` changes the case as ``petgran run --set`` does (the paper's
columns then stay empty unless the rheology is still Table 2's).
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import petgran  # noqa: F401  (first: one BLAS thread, see petgran/__init__.py)
import petsc4py

petsc4py.init(sys.argv[:1])

import numpy as np  # noqa: E402

from petgran import options  # noqa: E402
from petgran.fem import postprocess  # noqa: E402
from petgran.io import case as cases  # noqa: E402
from petgran.problems import creeping  # noqa: E402
from petgran.errors import ConvergenceError  # noqa: E402
from petgran.solvers.cadoux import labelled  # noqa: E402
from petgran.io.output import machine  # noqa: E402

CASE = "cases/silo_creeping.toml"
MESHES = (670, 2703, 10403, 41509)
TABLE2_RHEOLOGY = {"mu": 0.5, "bi": 0.0, "re": 1.0}    # the paper's Table 2: its columns only for this
PAPER = {"mosek": (71, 116, 564, 6281), "mosek_its": (100, 29, 23, 17),
         "spg": (13, 69, 144, 1098), "spg_its": (88, 79, 33, 47)}
DEFAULT = "default (folded admm)"
CADOUX = {"petgran_inner_fold": "0"}           # the Cadoux loop from the first solve
SOLVERS = {
    DEFAULT: {"petgran_solver": "projected_gradient"},   # (auto hands over where it stagnates: not in this table)
    "apgd, Cadoux loop (previous default)": CADOUX,
    "apgd, Cadoux loop, inner factor 0.5": dict(CADOUX, petgran_inner_factor="0.5"),
    "apgd, Cadoux loop, warm start previous": dict(CADOUX, petgran_warm_start="previous"),
    "apgd, Cadoux loop, no outer check": dict(CADOUX, petgran_inner_outer_check="0"),
    "admm, Cadoux loop": dict(CADOUX, petgran_inner_method="admm"),
    "default, CG + BoomerAMG": {"petgran_A_ksp_type": "cg", "petgran_A_pc_type": "hypre"},
    "spg, Cadoux loop": dict(CADOUX, petgran_inner_method="spg"),
    "pg, Cadoux loop": dict(CADOUX, petgran_inner_method="pg"),
    "interior point (Clarabel)": {"petgran_solver": "interior_point"},
    "primal-dual, Coulomb form": {"petgran_solver": "primal_dual", "petgran_pd_form": "coulomb"},
    # linear at mu = 0.5 (bench/primal_dual/notes.md §13): a budget, or Mesh 2 runs for an hour
    "primal-dual, Cadoux form (30 iterations at most)": {"petgran_solver": "primal_dual", "petgran_pd_form": "cadoux",
                                                         "petgran_max_it": "30"},
}


def solve(case, settings):
    """The timed solve of one configuration; a setting the solve never read
    (a misspelt name would make the row a copy of another) ends the script."""
    with options.temporary(settings) as unread:
        start = time.perf_counter()
        solution = creeping.solve_creeping(case)
        seconds = time.perf_counter() - start
    if unread:
        raise SystemExit(f"{os.path.basename(sys.argv[0])}: options never read by the solve: "
                         + ", ".join(f"-{name}" for name in unread))
    return solution, seconds


def linear_solve_time(case):
    """One solve A u = l with the default velocity KSP, set-up included;
    returns (seconds, discretisation)."""
    from petgran.linalg.delassus import velocity_solver
    disc, _, system = creeping.distribute_case(case)
    u = system.l.duplicate()
    start = time.perf_counter()
    ksp = velocity_solver(system.A)
    ksp.solve(system.l, u)
    seconds = time.perf_counter() - start
    for obj in (ksp, u):
        obj.destroy()
    system.destroy()
    return seconds, disc


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench")
    parser.add_argument("--quick", action="store_true", help="the two coarsest meshes only")
    parser.add_argument("--meshes", type=int, nargs="*", help="mesh numbers to run (default: all, or 1 2)")
    parser.add_argument("--ref-solver", default="interior_point",
                        choices=("interior_point", "projected_gradient", "primal_dual", "none"),
                        help="solver of the reference run")
    parser.add_argument("--solvers", nargs="*", choices=tuple(SOLVERS), help="solvers to run (default: all)")
    parser.add_argument("--append", action="store_true",
                        help="keep the rows of other meshes already in OUT/table2.json")
    parser.add_argument("--tol", type=float, default=1e-2, help="FB tolerance (max over points)")
    parser.add_argument("--ref-tol", type=float, default=1e-4, help="FB tolerance of the reference run")
    parser.add_argument("--ref-cache", metavar="DIR",
                        help="read the reference velocity from DIR if there, else compute and save it")
    parser.add_argument("--max-it", type=int, default=2000)
    parser.add_argument("--sweep", type=float, nargs="*", default=[1e-1, 1e-3],
                        help="extra tolerances for the work-precision plot (default and interior point)")
    parser.add_argument("--sweep-solvers", nargs="*", choices=tuple(SOLVERS),
                        default=[DEFAULT, "interior point (Clarabel)"], help="the solvers --sweep runs")
    parser.add_argument("--default-tols", type=float, nargs="*", default=[],
                        help="extra tolerances for the default solver alone")
    parser.add_argument("--ranks", type=int, default=2, help="MPI ranks of the parallel run (0: none)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a case setting, as petgran run --set (repeatable), e.g. rheology.mu=0.1")
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)
    numbers = args.meshes or ((1, 2) if args.quick else (1, 2, 3, 4))
    rows = []
    if args.append and os.path.exists(os.path.join(args.out, "table2.json")):
        with open(os.path.join(args.out, "table2.json")) as handle:
            rows = [r for r in json.load(handle)["rows"] if r["mesh"] not in numbers]
    for index, vertices in ((n - 1, MESHES[n - 1]) for n in numbers):
        case = cases.load(CASE, [f"mesh.vertices={vertices}"] + args.set)
        common = {"petgran_residual": "fischer_burmeister", "petgran_max_it": str(args.max_it)}
        linear, disc = linear_solve_time(case)
        ref, reference = None, "none"
        if args.ref_solver != "none":
            ref = reference_solution(args, index + 1, case, disc, common)
            reference = f"{args.ref_solver.replace('_', ' ')}, FB < {args.ref_tol:g}"
        chosen = args.solvers or tuple(SOLVERS)
        runs = [(name, SOLVERS[name], args.tol) for name in chosen]
        runs += [(name, SOLVERS[name], tol) for tol in args.sweep for name in args.sweep_solvers if name in chosen]
        runs += [(DEFAULT, SOLVERS[DEFAULT], tol) for tol in args.default_tols if DEFAULT in chosen]
        for name, settings, tol in runs:
            row = {"mesh": index + 1, "vertices": disc.mesh.p.shape[1],
                   "velocity_dofs": disc.basis.N, "constraint_points": disc.n_points,
                   "solver": name, "tol": tol, "linear_solve_seconds": linear, "reference": reference}
            label = f"mesh {index + 1} ({row['vertices']} vertices) {name:28s} FB < {tol:g}"
            try:
                sol, seconds = solve(case, dict(common, petgran_tol=str(tol), **settings))
            except ConvergenceError as err:
                # the history of a loop that stopped short, for fig15 (none if something else failed)
                row.update(status=f"not converged: {err}", history=labelled(err.history) if err.history else None)
                rows.append(row)
                print(f"{label} {err}", flush=True)
                continue
            st = sol.statistics
            row.update(status="ok", seconds=seconds, fixed_point_iterations=st["fixed_point_iterations"],
                       inner_iterations=st["inner_iterations"], delassus_products=st["delassus_products"],
                       fb_residual=st["fischer_burmeister_residual"],
                       velocity_error=velocity_error(sol.velocity, ref),
                       ratio_to_linear_solve=seconds / linear,
                       solve_ratio_to_linear_solve=_nonsmooth_seconds(sol.timings) / linear,
                       timings=sol.timings, history=st["history"], fold_history=st["fold_history"])
            rows.append(row)
            print(f"{label} {seconds:8.2f} s "
                  f"its {row['fixed_point_iterations']:4d} products {row['delassus_products']:6d} "
                  f"FB {row['fb_residual']:.1e} velocity error {_format(row['velocity_error'])}", flush=True)
        if args.ranks > 1 and DEFAULT in chosen:
            serial = next(r for r in rows if r["mesh"] == index + 1 and r["solver"] == DEFAULT
                          and r["tol"] == args.tol)
            rows.append(parallel_row(args, vertices, serial, ref))
    rows.sort(key=lambda r: r["mesh"])       # stable: each mesh keeps its run order
    write(args, rows)


class Reference:
    """The reference velocity on the discretisation of the table's runs."""

    def __init__(self, disc, velocity):
        self.disc, self.velocity = disc, velocity


def reference_solution(args, mesh, case, disc, common):
    """The --ref-solver run at --ref-tol, stagnation test off; with
    --ref-cache read from (or saved to) DIR/reference-mesh<N>-<solver>-<tol>.npz,
    checked against the number of velocity dofs."""
    path = None
    if args.ref_cache:
        settings = "".join(f"-{a}" for a in args.set)
        path = os.path.join(args.ref_cache, f"reference-mesh{mesh}-{args.ref_solver}-{args.ref_tol:g}{settings}.npz")
        if os.path.exists(path):
            stored = np.load(path)
            if stored["velocity"].shape != (disc.basis.N,):
                sys.exit(f"table2: {path} has {stored['velocity'].shape[0]} velocity dofs, the mesh has "
                         f"{disc.basis.N}: delete it to recompute")
            print(f"mesh {mesh}: reference read from {path} (computed in {float(stored['seconds']):.1f} s, "
                  f"FB {float(stored['fb_residual']):.1e})", flush=True)
            return Reference(disc, stored["velocity"])
    sol, seconds = solve(case, dict(common, petgran_tol=str(args.ref_tol), petgran_stagnation="0",
                                    petgran_solver=args.ref_solver))
    fb = sol.statistics["fischer_burmeister_residual"]
    print(f"mesh {mesh}: reference ({args.ref_solver}, FB < {args.ref_tol:g}) in {seconds:.1f} s", flush=True)
    if path:
        os.makedirs(args.ref_cache, exist_ok=True)
        np.savez(path, velocity=sol.velocity, seconds=seconds, fb_residual=fb)
    return Reference(disc, sol.velocity)


def velocity_error(velocity, ref, vertices_only=False):
    """max-norm error relative to the reference velocity (None without a reference)."""
    if ref is None:
        return None
    exact = postprocess.vertex_velocity(ref.disc, ref.velocity) if vertices_only else ref.velocity
    return float(np.abs(velocity - exact).max() / np.abs(ref.velocity).max())


def _format(error):
    return "" if error is None else f"{error:.1e}"


def mpiexec_env():
    """The environment of an mpiexec command (OpenMPI run as root)."""
    return dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")


def parallel_row(args, vertices, serial, ref):
    """The default solver under mpiexec, through the command line."""
    import meshio
    out = tempfile.mkdtemp(prefix="petgran-table2-")
    env = mpiexec_env()
    command = ["mpiexec", "-n", str(args.ranks), os.path.join(os.path.dirname(sys.executable), "petgran"),
               "run", CASE, "--set", f"mesh.vertices={vertices}", *(w for a in args.set for w in ("--set", a)),
               "--out", out,
               "-petgran_residual", "fischer_burmeister", "-petgran_tol", str(args.tol),
               "-petgran_max_it", str(args.max_it)]
    row = {k: serial[k] for k in ("mesh", "vertices", "velocity_dofs", "constraint_points",
                                  "linear_solve_seconds", "reference")}
    row.update(solver=f"{DEFAULT}, mpiexec -n {args.ranks}", tol=args.tol)
    done = subprocess.run(command, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        row.update(status=f"failed: {done.stderr.strip().splitlines()[-1] if done.stderr else done.returncode}")
        return row
    with open(os.path.join(out, "summary.json")) as handle:
        summary = json.load(handle)
    velocity = meshio.read(os.path.join(out, "fields.xdmf")).point_data["velocity"]
    st = summary["solver"]
    seconds = sum(summary["timings"].values())      # assembly + setup + solve, as serial
    row.update(status="ok", seconds=seconds, fixed_point_iterations=st["fixed_point_iterations"],
               inner_iterations=st["inner_iterations"], delassus_products=st["delassus_products"],
               fb_residual=st["fischer_burmeister_residual"],
               velocity_error=velocity_error(velocity, ref, vertices_only=True),
               ratio_to_linear_solve=seconds / serial["linear_solve_seconds"],
               solve_ratio_to_linear_solve=(_nonsmooth_seconds(summary["timings"])
                                            / serial["linear_solve_seconds"]),
               timings=summary["timings"],
               speedup=serial["seconds"] / seconds if serial.get("status") == "ok" else None,
               history=st["history"], fold_history=st["fold_history"])
    print(f"mesh {row['mesh']} {row['solver']:28s} {seconds:8.2f} s speed-up {row['speedup']}", flush=True)
    return row


def _nonsmooth_seconds(timings):
    """The nonsmooth solve once A and H are assembled: their PETSc copies,
    the factorisation, the solver's set-up and the solve."""
    return timings["setup"] + timings["solve"]


def write(args, rows):
    info = machine()
    with open(os.path.join(args.out, "table2.json"), "w") as handle:
        json.dump({"machine": info, "tol": args.tol, "settings": args.set, "rows": rows}, handle, indent=1,
                  default=lambda value: value.item())      # numpy scalars
    case = cases.load(CASE, args.set)
    rheology = case["rheology"]
    paper_rheology = all(rheology[key] == value for key, value in TABLE2_RHEOLOGY.items())
    lines = [f"# Table 2: creeping silo, {case['discretisation']['element']}, mu = {rheology['mu']:g}, "
             f"Re = {rheology['re']:g}, Bi = {rheology['bi']:g} (§6.4)", "",
             f"Machine: {info['cpu']}, {info['cores']} cores ({info['node']}); one process unless "
             "the solver says mpiexec.  Command: `make bench-table2` (bench/), `make bench-tight` (bench/tight/) or "
             "`make bench-tight-mu01` (bench/tight_mu01/), "
             "the Makefile's lines of `scripts/table2.py`.  "
             "Stopping test: Fischer-Burmeister residual (max over points, stress units) below the "
             "FB tol column.  Velocity error: max-norm, relative, against the reference run of the "
             "last column.  Seconds: assembly + set-up + solve.  One linear solve: the "
             "default velocity solver (CHOLMOD Cholesky) on the same A, factorisation included.  "
             "Set-up + solve: the seconds without the assembly of A, H and the right-hand sides "
             "(set-up: their PETSc copies, the factorisation, the inner solver's set-up).  "
             + (f"Case settings: `{' '.join('--set ' + a for a in args.set)}`.  " if args.set else "")
             + ("Paper: 4-core Xeon W3520 (2009), Rheolef + MOSEK, tolerance not stated." if paper_rheology else
                "Paper: not at this rheology (its columns empty)."), "",
             "| mesh | vertices | velocity dofs | points | solver | FB tol | s | fixed-point its | inner its "
             "| Delassus products | FB residual | velocity error | one linear solve (s) | s / linear solve "
             "| set-up + solve / linear solve | MPI speed-up | paper SPG s (its) | paper MOSEK s (its) "
             "| reference |",
             "|" + "---|" * 19]
    for r in rows:
        m = r["mesh"] - 1
        paper = (f"{PAPER['spg'][m]} ({PAPER['spg_its'][m]}) | {PAPER['mosek'][m]} ({PAPER['mosek_its'][m]})"
                 if paper_rheology else " | ")
        head = (f"| {r['mesh']} | {r['vertices']} | {r['velocity_dofs']} | {r['constraint_points']} "
                f"| {r['solver']} | {r['tol']:g} ")
        if r["status"] != "ok":
            status = r["status"].split(";")[0] + ("; stagnated" if "stagnated" in r["status"] else "")
            lines.append(head + f"| {status} | | | | | | {r['linear_solve_seconds']:.3g} | | | "
                         f"| {paper} | {r['reference']} |")
            continue
        speedup = f"{r['speedup']:.2f}" if r.get("speedup") else ""
        lines.append(head + f"| {r['seconds']:.2f} | {r['fixed_point_iterations']} | {r['inner_iterations']} "
                     f"| {r['delassus_products']} | {r['fb_residual']:.1e} | {_format(r['velocity_error'])} "
                     f"| {r['linear_solve_seconds']:.3g} | {r['ratio_to_linear_solve']:.0f} "
                     f"| {r['solve_ratio_to_linear_solve']:.1f} | {speedup} | {paper} "
                     f"| {r['reference']} |")
    with open(os.path.join(args.out, "table2.md"), "w") as handle:
        handle.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    plot(args, rows, info)


def plot(args, rows, info):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ok = [r for r in rows if r["status"] == "ok"]
    measured = [r for r in ok if r["velocity_error"] is not None]
    curves = [r for r in rows if r.get("history")]            # converged or not
    meshes_run = sorted({r["mesh"] for r in curves})[:2] or [None]
    fig, axes = plt.subplots(1, len(meshes_run), figsize=(6 * len(meshes_run), 4.5), squeeze=False)
    for ax, m in zip(axes[0], meshes_run):
        ax.set_prop_cycle(color=plt.cm.tab20(np.linspace(0.0, 1.0, 20)))     # more solvers than tab10
        for r in (r for r in curves if r["mesh"] == m and r["tol"] == args.tol):
            # the fold's outer tests between the fixed point's own iterations
            history, fold = r["history"], r.get("fold_history") or {"seconds": [], "residual": []}
            curve = sorted(zip(history["seconds"] + fold["seconds"], history["residual"] + fold["residual"]))
            ax.loglog([t for t, _ in curve], [res for _, res in curve], marker=".",
                      label=r["solver"] + ("" if r["status"] == "ok" else " (stopped)"))
        ax.set(title=f"Mesh {m}", xlabel="wall time of the solver's loop (s, log)",
               ylabel="Fischer-Burmeister residual (max over points)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"Fig. 15 (creeping silo): {info['cpu']}, {info['cores']} cores")
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "fig15.png"), dpi=110)
    # one panel per mesh, one colour per solver in every panel, one legend
    solvers = sorted({r["solver"] for r in measured})
    colours = dict(zip(solvers, plt.cm.tab20(np.linspace(0.0, 1.0, max(len(solvers), 2)))))
    meshes = sorted({r["mesh"] for r in measured})
    fig, axes = plt.subplots(1, max(len(meshes), 1), figsize=(5 * max(len(meshes), 1), 4.8), squeeze=False)
    for ax, m in zip(axes[0], meshes):
        for name in solvers:
            pts = sorted((r["seconds"], max(r["velocity_error"], 1e-16), r["tol"])
                         for r in measured if r["mesh"] == m and r["solver"] == name)
            if not pts:
                continue
            ax.loglog([p[0] for p in pts], [p[1] for p in pts], marker="o", color=colours[name],
                      label=name)
            if len(pts) > 1:                  # a tolerance sweep: label its points
                for p in pts:
                    ax.annotate(f"{p[2]:g}", (p[0], p[1]), fontsize=7, color=colours[name],
                                xytext=(3, 3), textcoords="offset points")
        ax.set(title=f"Mesh {m}", xlabel="wall time (s)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("relative velocity error (max norm)")
    handles = {label: handle for ax in axes[0] for handle, label in zip(*ax.get_legend_handles_labels())}
    if handles:
        fig.legend(handles.values(), handles.keys(), loc="lower center", ncol=4, fontsize=8)
    fig.suptitle(f"Work-precision, creeping silo (sweep labels: FB tolerance; others at {args.tol:g}): "
                 f"{info['cpu']}, {info['cores']} cores")
    fig.tight_layout(rect=(0, 0.04 + 0.035 * ((len(handles) + 3) // 4), 1, 1))
    fig.savefig(os.path.join(args.out, "work_precision.png"), dpi=110)


if __name__ == "__main__":
    main()
