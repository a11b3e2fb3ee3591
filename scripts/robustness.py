"""How robust the dual solver is: Delassus products of the creeping silo
over families of nearby meshes, tolerances and inner factors of the Cadoux
loop (with the default folded first solve, the factor only matters after
a stalled fold; --options="-petgran_inner_fold 0": the Cadoux loop alone).

    python scripts/robustness.py --out bench [--families mesh4 small mesh3] [--factors 0.3 0.4 0.5]
                                 [--options="-petgran_anderson_depth 3 ..."]

Table 2 has one mesh per size, and near the tolerance the loop's path
depends on the mesh, so a setting is judged here on families of meshes of
about the same size.  Every run: the first-order path alone
(-petgran_solver projected_gradient), FB residual, stagnation test off,
-petgran_max_it 400, one after the other in this process, plus the PETSc
options of --options (judge any setting on the families).  Writes
OUT/robustness.md and OUT/robustness.json.
"""
import argparse
import json
import os
import shlex

from table2 import solve  # Table 2's timed solve; importing table2 also sets up petgran and PETSc

from petgran import options
from petgran.io import case as cases
from petgran.errors import ConvergenceError
from petgran.io.output import machine

# family: (vertices requested, FB tolerances)
FAMILIES = {
    "mesh4": ((40000, 41000, 41509, 42000, 43000), (1e-2,)),
    "mesh3": ((9800, 10403, 11000), (1e-2, 5e-3)),
    "small": ((2500, 2703, 2900, 3100, 3300), (1e-2, 5e-3, 2e-3)),
    "mesh1": ((600, 670, 750), (1e-2,)),     # seconds: a check of the script, not of a setting
}
MAX_IT = 400


def parse_options(text):
    """'-name value -flag ...' → {name: value or None} (PETSc's syntax)."""
    settings, name = {}, None
    for word in shlex.split(text):
        if options.is_name(word):
            name = word.lstrip("-")
            settings[name] = None
        elif name is not None and settings[name] is None:
            settings[name] = word
        else:
            raise SystemExit(f"robustness.py: --options: value {word!r} without an option name")
    return settings


def run(vertices, tol, factor, extra):
    case = cases.load("cases/silo_creeping.toml", [f"mesh.vertices={vertices}"])
    settings = {"petgran_solver": "projected_gradient", "petgran_residual": "fischer_burmeister",
                "petgran_tol": str(tol), "petgran_inner_factor": str(factor), "petgran_stagnation": "0",
                "petgran_max_it": str(MAX_IT), **extra}
    row = {"vertices": vertices, "tol": tol, "factor": factor}
    try:
        solution, seconds = solve(case, settings)
    except ConvergenceError as err:
        row.update(status=f"not converged: {err}")
        return row
    statistics = solution.statistics
    row.update(status="ok", seconds=seconds, products=statistics["delassus_products"],
               iterations=statistics["fixed_point_iterations"])
    return row


def write(out, families, factors, extra, rows):
    info = machine()
    with open(os.path.join(out, "robustness.json"), "w") as handle:
        json.dump({"machine": info, "max_it": MAX_IT, "options": extra, "rows": rows}, handle, indent=1)
    shown = " ".join(f"-{k}" + ("" if v is None else f" {v}") for k, v in extra.items())
    lines = ["# Robustness of the inner factor: Delassus products over mesh families", "",
             f"Machine: {info['cpu']}, {info['cores']} cores; `scripts/robustness.py`.  Creeping silo "
             f"(cases/silo_creeping.toml), FB residual, stagnation test off, at most {MAX_IT} "
             "fixed-point iterations (—: not converged)" + (f", options `{shown}`" if shown else "")
             + ".  Cells: products (seconds).", ""]
    for family in families:
        vertices, tols = FAMILIES[family]
        lines += [f"## {family}", "", "| vertices | FB tol | " + " | ".join(f"factor {f:g}" for f in factors) + " |",
                  "|---" * (2 + len(factors)) + "|"]
        for t in tols:
            totals = dict.fromkeys(factors, 0)
            for v in vertices:
                cells = []
                for factor in factors:
                    r = next(r for r in rows if (r["vertices"], r["tol"], r["factor"]) == (v, t, factor))
                    if r["status"] == "ok":
                        cells.append(f"{r['products']} ({r['seconds']:.0f})")
                        totals[factor] += r["products"]
                    else:
                        cells.append("—")
                lines.append(f"| {v} | {t:g} | " + " | ".join(cells) + " |")
            lines.append(f"| sum | {t:g} | " + " | ".join(str(totals[f]) for f in factors) + " |")
        lines.append("")
    with open(os.path.join(out, "robustness.md"), "w") as handle:
        handle.write("\n".join(lines))
    print("\n".join(lines))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench")
    parser.add_argument("--families", nargs="*", choices=tuple(FAMILIES), default=["mesh4", "mesh3", "small"])
    parser.add_argument("--factors", type=float, nargs="*", default=[0.3, 0.4, 0.5],
                        help="-petgran_inner_factor values (0.3 is the default)")
    parser.add_argument("--options", default="", help="PETSc options added to every run, e.g. "
                        "--options=\"-petgran_anderson_depth 3\" (with '=': the value starts with a dash)")
    args = parser.parse_args()
    extra = parse_options(args.options)
    os.makedirs(args.out, exist_ok=True)
    rows = []
    for family in args.families:
        vertices, tols = FAMILIES[family]
        for factor in args.factors:
            for tol in tols:
                for v in vertices:
                    row = run(v, tol, factor, extra)
                    rows.append(row)
                    result = (f"{row['products']:6d} products {row['seconds']:7.1f} s" if row["status"] == "ok"
                              else row["status"][:100])
                    print(f"{family} V={v} FB < {tol:g} factor {factor:g}: {result}", flush=True)
    write(args.out, args.families, args.factors, extra, rows)


if __name__ == "__main__":
    main()
