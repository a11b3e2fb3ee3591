"""The velocity solvers behind the Delassus products, measured where they
are used: the default nonsmooth solve of the creeping silo (FB < --tol) on
each Table 2 mesh and on the 3D silo, once per linear solver, serial and
under mpiexec -n 2.

    python scripts/linear_solvers.py --out bench [--meshes 1 2 3 4] [--three-d-h 0.25 ...]
                                     [--ranks 1 2] [--tol 1e-2] [--solvers NAME ...] [--merge OLD.json]

Every run is its own ``petgran run`` process (one after the other, same
machine); its summary.json gives the set-up (PETSc copies of A and H, the
factorisation or AMG set-up, the inner solver's set-up), the solve, the
Delassus products and the KSP iterations.  Writes OUT/linear_solvers.md and
OUT/linear_solvers.json; --solvers runs only those named; --merge keeps an
earlier run's rows of the meshes and solvers not run now (``--ranks 2
--solvers ... --merge bench/linear_solvers.json``: those rows anew, the
others as they were; rows of solvers no longer listed are dropped).  A run that fails or passes --timeout is a row
with its reason, not a number.
"""
import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile

from table2 import MESHES, mpiexec_env  # (importing table2 also initialises PETSc, unused here)

from petgran.io.output import machine

WARM = ["-petgran_A_ksp_initial_guess_nonzero", "1"]
BOOMERAMG = ["-petgran_A_ksp_type", "cg", "-petgran_A_pc_type", "hypre", *WARM]
GAMG = ["-petgran_A_ksp_type", "cg", "-petgran_A_pc_type", "gamg", *WARM]   # the rigid-body modes: its near-null space
# name: (ranks, options)
SOLVERS = {
    "CHOLMOD (default)": (1, []),
    "MUMPS Cholesky": (1, ["-petgran_A_pc_factor_mat_solver_type", "mumps"]),
    "CG + BoomerAMG, warm start": (1, BOOMERAMG),
    "CG + GAMG, warm start": (1, GAMG),
    "CHOLMOD on each subdomain (default)": (2, []),
    "MUMPS distributed": (2, ["-petgran_A_pc_type", "cholesky"]),
    "CHOLMOD on each rank": (2, ["-petgran_A_pc_type", "redundant"]),
    "CG + BoomerAMG, warm start, distributed": (2, BOOMERAMG),
    "CG + GAMG, warm start, distributed": (2, GAMG),
}
DEFAULTS = {1: "CHOLMOD (default)", 2: "CHOLMOD on each subdomain (default)"}


def command(ranks):
    petgran = [sys.executable, "-m", "petgran.cli"]
    return petgran if ranks == 1 else ["mpiexec", "-n", str(ranks), *petgran]


def run(case, setting, ranks, settings, tol, timeout):
    """One solve in its own process: its summary.json, or the reason it has none."""
    with tempfile.TemporaryDirectory() as out:
        args = [*command(ranks), "run", case, "--set", setting, "--out", out, "-petgran_tol", str(tol),
                "-petgran_residual", "fischer_burmeister", *settings]
        try:
            done = subprocess.run(args, capture_output=True, text=True, timeout=timeout, env=mpiexec_env())
        except subprocess.TimeoutExpired:
            return None, f"over {timeout:g} s"
        if done.returncode != 0:
            lines = (done.stderr or done.stdout).strip().splitlines()
            return None, lines[-1] if lines else f"exit {done.returncode}"
        with open(os.path.join(out, "summary.json")) as handle:
            return json.load(handle), None


def row_of(number, name, ranks, summary, failure):
    row = {"mesh": number, "solver": name, "ranks": ranks}
    if summary is None:
        return dict(row, status=failure)
    timings, solver = summary["timings"], summary["solver"]
    return dict(row, status="ok", vertices=summary["mesh"]["vertices"],
                velocity_dofs=summary["mesh"]["velocity_dofs"], timings=timings,
                products=solver["delassus_products"], ksp_iterations=solver["ksp_iterations"],
                fb_residual=solver["fischer_burmeister_residual"])


def write(out, tol, rows, invocation):
    info = machine()
    with open(os.path.join(out, "linear_solvers.json"), "w") as handle:
        json.dump({"machine": info, "tol": tol, "rows": rows}, handle, indent=1)
    lines = ["# Velocity solvers of the Delassus products: creeping silo, default nonsmooth solve", "",
             f"Machine: {info['cpu']}, {info['cores']} cores; `python scripts/linear_solvers.py {invocation}` "
             f"(`make bench-linear`: every mesh).  FB < {tol:g}, the default solver otherwise.  Set-up: the PETSc "
             "copies of A and H, the factorisation or the AMG set-up, the inner solver's set-up.  "
             "Per product: the solve's seconds over its Delassus products (the two solves with A "
             "outside them included).  Versus default: set-up + solve over the default's of the same "
             "mesh and ranks.", "",
             "| mesh | vertices | velocity dofs | ranks | linear solver | set-up (s) | solve (s) "
             "| products | KSP iterations | per product (ms) | set-up + solve / default | FB residual |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        head = f"| {r['mesh']} | {r.get('vertices', '')} | {r.get('velocity_dofs', '')} | {r['ranks']} | {r['solver']} "
        if r["status"] != "ok":
            lines.append(head + f"| {r['status']} | | | | | | |")
            continue
        t = r["timings"]
        default = next((d for d in rows if d["mesh"] == r["mesh"] and d["solver"] == DEFAULTS[r["ranks"]]
                        and d["status"] == "ok"), None)
        versus = ((t["setup"] + t["solve"]) / (default["timings"]["setup"] + default["timings"]["solve"])
                  if default is not None else None)
        lines.append(head + f"| {t['setup']:.3g} | {t['solve']:.3g} | {r['products']} | {r['ksp_iterations']} "
                     f"| {1e3 * t['solve'] / r['products']:.3g} | "
                     + (f"{versus:.1f}" if versus is not None else "") + f" | {r['fb_residual']:.1e} |")
    with open(os.path.join(out, "linear_solvers.md"), "w") as handle:
        handle.write("\n".join(lines) + "\n")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench")
    parser.add_argument("--meshes", type=int, nargs="*", default=[1, 2, 3, 4], choices=range(1, 5))
    parser.add_argument("--three-d-h", type=float, nargs="*", default=[0.5, 0.25],
                        help="mesh sizes of the 3D silo (cases/silo_3d.toml)")
    parser.add_argument("--ranks", type=int, nargs="*", default=[1, 2], choices=(1, 2))
    parser.add_argument("--tol", type=float, default=1e-2, help="FB tolerance (max over points)")
    parser.add_argument("--timeout", type=float, default=900.0, help="seconds of one run before it is a failure")
    parser.add_argument("--solvers", nargs="*", choices=tuple(SOLVERS), default=tuple(SOLVERS), metavar="NAME",
                        help="the solvers to run, by their names in SOLVERS (default: all)")
    parser.add_argument("--merge", help="an earlier linear_solvers.json: its rows of what is not run now are kept")
    args = parser.parse_args()
    chosen = [name for name in SOLVERS if name in args.solvers and SOLVERS[name][0] in args.ranks]
    meshes = [(str(n), "cases/silo_creeping.toml", f"mesh.vertices={MESHES[n - 1]}") for n in args.meshes]
    meshes += [(f"3D h {h:g}", "cases/silo_3d.toml", f"mesh.h={h}") for h in args.three_d_h]
    kept = []
    if args.merge:
        with open(args.merge) as handle:
            run_now = {(label, name) for label, _, _ in meshes for name in chosen}
            kept = [r for r in json.load(handle)["rows"]
                    if r["solver"] in SOLVERS and (r["mesh"], r["solver"]) not in run_now]
    os.makedirs(args.out, exist_ok=True)
    invocation = shlex.join(sys.argv[1:])
    rows = list(kept)
    for label, case, setting in meshes:
        for name in chosen:
            ranks, settings = SOLVERS[name]
            summary, failure = run(case, setting, ranks, settings, args.tol, args.timeout)
            rows.append(row_of(label, name, ranks, summary, failure))
            r = rows[-1]
            print(f"mesh {label}, {name}: " + (r["status"] if r["status"] != "ok" else
                  f"set-up {r['timings']['setup']:.3g} s, solve {r['timings']['solve']:.3g} s, "
                  f"{r['products']} products"), flush=True)
            rows.sort(key=_order)
            write(args.out, args.tol, rows, invocation)


def _order(row):
    """Ranks, then the 2D meshes by number, the 3D ones coarse to fine, then SOLVERS' order."""
    mesh = row["mesh"]
    place = (1, -float(mesh.split()[-1])) if mesh.startswith("3D") else (0, float(mesh))
    return row["ranks"], place, list(SOLVERS).index(row["solver"])


if __name__ == "__main__":
    main()
