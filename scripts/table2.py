"""Table 2 and Fig. 15 of the paper (§6.4) on the creeping silo: time to a
Fischer–Burmeister tolerance per mesh and solver, beside the paper's figures.

    python scripts/table2.py --out bench [--quick] [--tol 1e-2] [--ref-tol 1e-4]

Writes OUT/table2.md, OUT/table2.json and OUT/fig15.png (FB residual against
wall time) and OUT/work_precision.png (velocity error against wall time).
Velocity errors are against a run of the default solver at --ref-tol; every
solver runs in the same process, one after the other, on the same machine.
"""
import argparse
import json
import os
import sys
import time

import petgran  # noqa: F401  (first: one BLAS thread, see petgran/__init__.py)
import petsc4py

petsc4py.init(sys.argv[:1])
from petsc4py import PETSc  # noqa: E402

import numpy as np  # noqa: E402

from petgran import case as cases, creeping, discretisation as fem, mesh as meshes  # noqa: E402
from petgran.errors import ConvergenceError  # noqa: E402
from petgran.output import machine  # noqa: E402

MESHES = (670, 2703, 10403, 41509)
PAPER = {"mosek": (71, 116, 564, 6281), "mosek_its": (100, 29, 23, 17),
         "spg": (13, 69, 144, 1098), "spg_its": (88, 79, 33, 47)}
SOLVERS = {
    "apgd (default)": {},
    "spg": {"petgran_inner_method": "spg"},
    "pg": {"petgran_inner_method": "pg"},
    "interior point (Clarabel)": {"petgran_solver": "interior_point"},
}


def solve(case, settings):
    opts = PETSc.Options()
    for key, value in settings.items():
        opts.setValue(key, value)
    try:
        start = time.perf_counter()
        solution = creeping.solve_creeping(case)
        return solution, time.perf_counter() - start
    finally:
        for key in settings:
            opts.delValue(key)


def linear_solve_time(case):
    """One solve A u = l with the default velocity KSP, set-up included."""
    from petgran.algebra import Layout
    from petgran.delassus import velocity_solver
    disc = fem.discretise(meshes.build(case["mesh"]), case["discretisation"]["element"],
                          re=case["rheology"]["re"], gravity=case["forcing"]["gravity"],
                          boundaries=case["boundary"])
    A, H, l, k = fem.eliminate_dirichlet(disc)
    layout = Layout.build(disc.basis.doflocs[:, ::2].T, disc.point_coords, disc.stress_size)
    A_p, l_p = layout.matrix(A, "velocity", "velocity"), layout.vector(l, "velocity")
    u = l_p.duplicate()
    start = time.perf_counter()
    ksp = velocity_solver(A_p)
    ksp.solve(l_p, u)
    return time.perf_counter() - start


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench")
    parser.add_argument("--quick", action="store_true", help="the two coarsest meshes only")
    parser.add_argument("--tol", type=float, default=1e-2, help="FB tolerance (max over points)")
    parser.add_argument("--ref-tol", type=float, default=1e-4, help="FB tolerance of the reference")
    parser.add_argument("--max-it", type=int, default=2000)
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)
    rows = []
    for index, vertices in enumerate(MESHES[:2] if args.quick else MESHES):
        case = cases.load("cases/silo_creeping.toml", [f"mesh.vertices={vertices}"])
        common = {"petgran_residual": "fischer_burmeister", "petgran_max_it": str(args.max_it)}
        ref, _ = solve(case, dict(common, petgran_tol=str(args.ref_tol)))
        scale = np.abs(ref.velocity).max()
        linear = linear_solve_time(case)
        for name, settings in SOLVERS.items():
            row = {"mesh": index + 1, "vertices": ref.disc.mesh.p.shape[1],
                   "velocity_dofs": ref.disc.basis.N, "constraint_points": ref.disc.n_points,
                   "solver": name, "linear_solve_seconds": linear}
            try:
                sol, seconds = solve(case, dict(common, petgran_tol=str(args.tol), **settings))
            except ConvergenceError as err:
                row.update(status=f"not converged: {err}")
                rows.append(row)
                continue
            st = sol.statistics
            row.update(status="ok", seconds=seconds, fixed_point_iterations=st["fixed_point_iterations"],
                       inner_iterations=st["inner_iterations"], delassus_products=st["delassus_products"],
                       fb_residual=st["fischer_burmeister_residual"],
                       velocity_error=float(np.abs(sol.velocity - ref.velocity).max() / scale),
                       ratio_to_linear_solve=seconds / linear, history=st["history"])
            rows.append(row)
            print(f"mesh {index + 1} ({row['vertices']} vertices) {name:28s} {seconds:8.2f} s "
                  f"its {row['fixed_point_iterations']:4d} products {row['delassus_products']:6d} "
                  f"FB {row['fb_residual']:.1e} velocity error {row['velocity_error']:.1e}", flush=True)
    write(args, rows)


def write(args, rows):
    info = machine()
    with open(os.path.join(args.out, "table2.json"), "w") as handle:
        json.dump({"machine": info, "tol": args.tol, "ref_tol": args.ref_tol, "rows": rows}, handle, indent=1)
    lines = [f"# Table 2: creeping silo, P2-P1d, mu = 0.5, Re = 1, Bi = 0 (§6.4)", "",
             f"Machine: {info['cpu']}, {info['cores']} cores ({info['node']}), one MPI rank.  "
             f"Stopping test: Fischer-Burmeister residual (max over points, stress units) "
             f"< {args.tol:g}; velocity error: max-norm, relative to a default-solver run at "
             f"FB < {args.ref_tol:g}.  Paper: 4-core Xeon W3520 (2009), Rheolef + MOSEK.", "",
             "| mesh | vertices | velocity dofs | points | solver | s | fixed-point its | inner its "
             "| Delassus products | FB residual | velocity error | one linear solve (s) | s / linear solve "
             "| paper SPG s (its) | paper MOSEK s (its) |",
             "|" + "---|" * 15]
    for r in rows:
        m = r["mesh"] - 1
        paper = (f"{PAPER['spg'][m]} ({PAPER['spg_its'][m]})", f"{PAPER['mosek'][m]} ({PAPER['mosek_its'][m]})")
        if r["status"] != "ok":
            lines.append(f"| {r['mesh']} | {r['vertices']} | {r['velocity_dofs']} | {r['constraint_points']} "
                         f"| {r['solver']} | {r['status'][:60]} | | | | | | {r['linear_solve_seconds']:.2f} | "
                         f"| {paper[0]} | {paper[1]} |")
            continue
        lines.append(f"| {r['mesh']} | {r['vertices']} | {r['velocity_dofs']} | {r['constraint_points']} "
                     f"| {r['solver']} | {r['seconds']:.2f} | {r['fixed_point_iterations']} "
                     f"| {r['inner_iterations']} | {r['delassus_products']} | {r['fb_residual']:.1e} "
                     f"| {r['velocity_error']:.1e} | {r['linear_solve_seconds']:.2f} "
                     f"| {r['ratio_to_linear_solve']:.0f} | {paper[0]} | {paper[1]} |")
    with open(os.path.join(args.out, "table2.md"), "w") as handle:
        handle.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    plot(args, rows, info)


def plot(args, rows, info):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ok = [r for r in rows if r["status"] == "ok"]
    meshes_run = sorted({r["mesh"] for r in ok})[:2]
    fig, axes = plt.subplots(1, len(meshes_run), figsize=(6 * len(meshes_run), 4.5), squeeze=False)
    for ax, m in zip(axes[0], meshes_run):
        for r in (r for r in ok if r["mesh"] == m):
            t = [h[1] for h in r["history"]]
            res = [h[2] for h in r["history"]]
            ax.semilogy(t, res, marker=".", label=r["solver"])
        ax.set(title=f"Mesh {m}", xlabel="wall time of the fixed point (s)",
               ylabel="Fischer-Burmeister residual (max over points)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.suptitle(f"Fig. 15 (creeping silo): {info['cpu']}")
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "fig15.png"), dpi=110)
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for name in SOLVERS:
        pts = [(r["seconds"], r["velocity_error"], r["mesh"]) for r in ok if r["solver"] == name]
        if pts:
            ax.loglog([p[0] for p in pts], [max(p[1], 1e-16) for p in pts], marker="o", label=name)
            for p in pts:
                ax.annotate(f"M{p[2]}", (p[0], max(p[1], 1e-16)))
    ax.set(xlabel="wall time (s)", ylabel="relative velocity error (max norm)",
           title=f"Work-precision, FB < {args.tol:g}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "work_precision.png"), dpi=110)


if __name__ == "__main__":
    main()
