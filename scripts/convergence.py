"""Spatial convergence of the Bingham plane Poiseuille flow (§6.1.2, Fig. 5).

usage: convergence.py --out DIR [--quick] [--max-seconds S] [--case CASE.toml] [PETSc options]

For every element pair and Bi in {0.5, 0.9}, solves cases/poiseuille.toml on
structured meshes with h = 2/ny and measures the relative L∞ and H¹ velocity
errors against the closed form (petgran.reference).  The levels
ny = 5, 15, 35, 75 (ny ← 2 ny + 5) keep both yield lines y = ±Bi, for
Bi = 0.5 and 0.9 alike, a quarter of a cell away from the nearest mesh line
on every level, so the refinement is self-similar with respect to the yield
surface: on a mesh line, P2 velocities are exact; at a cut position that
changes from level to level (e.g. ny = 2^k + 1 with Bi = 0.9), the errors
scatter and the fitted slopes mean little.  Observed orders are
least-squares slopes of log(error) against log(h) over the finest three
converged levels.  A level is skipped when the previous level of the same
pair took more than S/4 seconds; a solve that raises ConvergenceError is
recorded as "not converged", never as a result.

Writes DIR/convergence.csv, DIR/convergence.md (orders, results, machine),
DIR/convergence.png (error against h) and DIR/convergence_time.png (error
against wall time).
"""
import argparse
import csv
import os
import shlex
import sys
import time

import petgran  # noqa: F401  (before numpy and PETSc: one BLAS thread, see petgran/__init__.py)
import numpy as np

PAIRS = ("P1-P1", "P2-P1", "P2-P1d", "P3-P2d", "P4-P1d")
BINGHAM_NUMBERS = (0.5, 0.9)
CELLS_ACROSS = (5, 15, 35, 75)          # ny ← 2 ny + 5: y = ±Bi a quarter cell off a mesh line
QUICK_LEVELS = 3
FIT_LEVELS = 3
CHANNEL_HEIGHT = 2.0                    # |y| <= 1
NORMS = (("linf", "L∞"), ("h1", "H¹"))
COLUMNS = ("pair", "bi", "h", "vertices", "velocity_dofs", "linf", "h1", "seconds", "products",
           "fixed_point_iterations", "assembly", "setup", "solve", "status")


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     epilog="Unrecognised -options are passed to PETSc.")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--quick", action="store_true",
                        help=f"only the {QUICK_LEVELS} coarsest meshes")
    parser.add_argument("--max-seconds", type=float, default=120.0,
                        help="skip a level when the previous one took more than a quarter of this")
    parser.add_argument("--case", default="cases/poiseuille.toml", help="Poiseuille case file")
    args, petsc_args = parser.parse_known_args(argv)
    unknown = [a for a in petsc_args if a.startswith("--")]
    if unknown:
        parser.error(f"unknown argument {unknown[0]!r}")
    return args, petsc_args


def solve_level(cases, creeping, reference, errors, case_path, pair, bi, ny):
    """One solve; returns a row of COLUMNS."""
    h = CHANNEL_HEIGHT / ny
    row = dict.fromkeys(COLUMNS, "")
    row.update(pair=pair, bi=bi, h=h)
    case = cases.load(case_path, [f"rheology.bi={bi}", f"discretisation.element={pair}", f"mesh.h={h}"])
    start = time.perf_counter()
    try:
        sol = creeping.solve_creeping(case)
    except errors.ConvergenceError as err:
        row.update(seconds=time.perf_counter() - start, status=f"not converged: {err}")
        return row
    err = reference.errors("poiseuille", sol.disc.basis, sol.velocity, case)
    t = sol.timings
    row.update(vertices=sol.disc.mesh.p.shape[1], velocity_dofs=sol.disc.basis.N,
               linf=err["linf"], h1=err["h1"],
               seconds=t["assembly"] + t["setup"] + t["solve"],
               products=sol.statistics["delassus_products"],
               fixed_point_iterations=sol.statistics["fixed_point_iterations"],
               assembly=t["assembly"], setup=t["setup"], solve=t["solve"], status="ok")
    return row


def observed_order(rows, norm):
    """Least-squares slope of log(err) on log(h) over the finest FIT_LEVELS
    converged levels; (order, levels used) or (nan, n) with fewer than 2."""
    ok = sorted((r for r in rows if r["status"] == "ok"), key=lambda r: r["h"])[:FIT_LEVELS]
    if len(ok) < 2:
        return float("nan"), len(ok)
    h = np.log([r["h"] for r in ok])
    e = np.log([r[norm] for r in ok])
    return float(np.polyfit(h, e, 1)[0]), len(ok)


def _fmt(value, spec):
    return "" if value == "" else format(value, spec)


def orders_table(results):
    head = ["pair"] + [f"Bi={bi} {label}" for bi in BINGHAM_NUMBERS for _, label in NORMS] + ["levels fitted"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for pair in PAIRS:
        cells, used = [], []
        for bi in BINGHAM_NUMBERS:
            rows = results[pair, bi]
            for norm, _ in NORMS:
                order, n = observed_order(rows, norm)
                cells.append("—" if np.isnan(order) else f"{order:.2f}")
            hs = sorted(r["h"] for r in rows if r["status"] == "ok")[:FIT_LEVELS]
            used.append(f"Bi={bi}: {n} (h {hs[-1]:.3g}→{hs[0]:.3g})" if hs else f"Bi={bi}: 0")
        lines.append("| " + " | ".join([pair] + cells + ["; ".join(used)]) + " |")
    return "\n".join(lines)


def results_table(results):
    head = ["pair", "Bi", "h", "vertices", "velocity dofs", "L∞ rel. error", "H¹ rel. error",
            "seconds", "fixed-point its", "Delassus products", "status"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (pair, bi), rows in results.items():
        for r in rows:
            status = r["status"].split(":")[0]
            lines.append("| " + " | ".join([
                pair, f"{bi}", f"{r['h']:.4f}", str(r["vertices"]), str(r["velocity_dofs"]),
                _fmt(r["linf"], ".3e"), _fmt(r["h1"], ".3e"), _fmt(r["seconds"], ".2f"),
                str(r["fixed_point_iterations"]), str(r["products"]), status]) + " |")
    return "\n".join(lines)


def write_csv(path, results):
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS)
        writer.writeheader()
        for rows in results.values():
            writer.writerows(rows)


def plot(path, results, abscissa, xlabel, title, with_orders):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(NORMS), len(BINGHAM_NUMBERS), figsize=(11, 8.5), squeeze=False)
    markers = dict(zip(PAIRS, "osD^v"))
    for i, (norm, label) in enumerate(NORMS):
        for j, bi in enumerate(BINGHAM_NUMBERS):
            ax = axes[i, j]
            for k, pair in enumerate(PAIRS):
                ok = [r for r in results[pair, bi] if r["status"] == "ok"]
                if not ok:
                    continue
                name = pair
                if with_orders:
                    order, _ = observed_order(results[pair, bi], norm)
                    if not np.isnan(order):
                        name = f"{pair} (order {order:.2f})"
                ax.loglog([r[abscissa] for r in ok], [r[norm] for r in ok], marker=markers[pair],
                          color=f"C{k}", label=name)
            if abscissa == "h":
                ax.invert_xaxis()
            ax.set_title(f"Bi = {bi}")
            ax.set_xlabel(xlabel)
            ax.set_ylabel(f"relative {label} error of u")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    args, petsc_args = parse_args(sys.argv[1:] if argv is None else argv)
    from petgran.io import case as cases
    base = cases.load(args.case)

    import petsc4py
    petsc4py.init([sys.argv[0]] + shlex.split(base["solver"]["options"]) + petsc_args)
    from petgran import errors
from petgran.fem import reference
from petgran.io import output
from petsc4py import PETSc
from petgran.problems import creeping

    levels = CELLS_ACROSS[:QUICK_LEVELS] if args.quick else CELLS_ACROSS
    os.makedirs(args.out, exist_ok=True)
    results, study_start = {}, time.perf_counter()
    for pair in PAIRS:
        for bi in BINGHAM_NUMBERS:
            rows, previous = [], 0.0
            for ny in levels:
                if previous > args.max_seconds / 4:
                    row = dict.fromkeys(COLUMNS, "")
                    row.update(pair=pair, bi=bi, h=CHANNEL_HEIGHT / ny,
                               status=f"skipped: previous level took {previous:.0f} s > "
                                      f"{args.max_seconds:g}/4 s")
                else:
                    row = solve_level(cases, creeping, reference, errors, args.case, pair, bi, ny)
                    previous = row["seconds"]
                rows.append(row)
                print(f"{pair:7s} Bi={bi} h={row['h']:.4f} linf={_fmt(row['linf'], '.3e'):9s} "
                      f"h1={_fmt(row['h1'], '.3e'):9s} {_fmt(row['seconds'], '.2f'):>7s} s "
                      f"{row['status']}", flush=True)
            results[pair, bi] = rows
    total = time.perf_counter() - study_start

    write_csv(os.path.join(args.out, "convergence.csv"), results)
    title = f"Bingham plane Poiseuille, structured meshes h = 2/ny, ny = {', '.join(map(str, levels))}"
    plot(os.path.join(args.out, "convergence.png"), results, "h", "h = 2/ny", title, True)
    plot(os.path.join(args.out, "convergence_time.png"), results, "seconds",
         "wall time of the solve (assembly + setup + solve) [s]", title, False)
    machine = output.machine()
    orders = orders_table(results)
    command = " ".join(shlex.quote(a) for a in [sys.executable, "scripts/convergence.py"]
                       + (sys.argv[1:] if argv is None else list(argv)))
    report = "\n".join([
        "# Convergence of the Bingham plane Poiseuille flow (§6.1.2, Fig. 5)",
        "",
        f"Structured meshes of [-1, 0] x [-1, 1], ny = {', '.join(map(str, levels))} cells across "
        "the channel (h = 2/ny, nx = round(1/h)); on every level the yield lines y = ±Bi "
        "(Bi = 0.5 and 0.9) lie a quarter of a cell from the nearest mesh line.  "
        "Errors are relative to the closed form (petgran/reference.py).  Observed orders: "
        f"least-squares slope of log(error) against log(h) over the finest {FIT_LEVELS} converged levels.",
        "",
        "## Observed orders",
        "",
        orders,
        "",
        "## Results",
        "",
        results_table(results),
        "",
        f"Levels are skipped when the previous level of the same pair and Bi took more than "
        f"{args.max_seconds:g}/4 s; seconds = assembly + setup + solve (sol.timings).",
        "",
        "## Run",
        "",
        f"- command: `{command}`",
        f"- machine: {machine['cpu']}, {machine['cores']} cores ({machine['node']})",
        f"- PETSc {'.'.join(map(str, PETSc.Sys.getVersion()))}, options: `{' '.join(petsc_args) or '(defaults)'}`",
        f"- total wall time of the study: {total:.0f} s",
        "",
    ])
    with open(os.path.join(args.out, "convergence.md"), "w") as handle:
        handle.write(report)
    print()
    print(orders)
    print(f"\ntotal wall time {total:.0f} s; written {args.out}/convergence.{{csv,md,png}}, "
          f"{args.out}/convergence_time.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
