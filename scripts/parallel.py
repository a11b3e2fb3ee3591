"""Serial against two ranks on the creeping silo: wall time split, memory per rank, MPI traffic, velocity solvers.

    python scripts/parallel.py --out bench/parallel [--quick] [--repeats N] [--three-d-h H]

Runs ``cases/silo_creeping.toml`` (Table 2, FB < 1e-2) on Meshes 3 and 4,
serially (CHOLMOD) and on two ranks with each two-rank velocity solver:
CHOLMOD on each rank's subdomain with a dense interface (the default),
MUMPS's distributed Cholesky (its analysis on rank 0: Debian's MUMPS has no
parallel ordering) and CHOLMOD of the whole A on every rank (PCREDUNDANT); then the 3D
silo (``cases/silo_3d.toml`` at mesh.h = H, 0.19 by default: 53 370
tetrahedra) serially and on two ranks with the default and MUMPS, once
(about 35 min).  Every 2D configuration runs ``--repeats`` times, interleaved, and the
medians are reported: the whole run's wall time (the process, from the
outside), its assembly (mesh, distribution, local assembly, elimination),
set-up (factorisation, solver), solve and the rest (start-up, fields,
output), the peak resident memory of each rank, PETSc's MPI messages and
bytes per rank (``-log_view``), the Delassus products and the residual, and
the speed-up and memory ratio against the serial run.  Writes
OUT/parallel.md and OUT/parallel.json.
--quick: Mesh 3 only, one repeat, no 3D silo.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import time

from petgran.io.output import machine

MESHES = {  # label: (case, --set)
    "2D Mesh 3": ("cases/silo_creeping.toml", "mesh.vertices=10403"),
    "2D Mesh 4": ("cases/silo_creeping.toml", "mesh.vertices=41509"),
}
MPI_ENV = {"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1"}
PARTS = ("assembly_mesh", "assembly_distribution", "assembly_cells", "assembly_system")
CONFIGURATIONS = [  # (name, ranks, options)
    ("serial, CHOLMOD (default)", 1, []),
    ("2 ranks, CHOLMOD on each subdomain (default)", 2, []),
    ("2 ranks, MUMPS distributed", 2, ["-petgran_A_pc_type", "cholesky"]),
    ("2 ranks, CHOLMOD on each rank", 2, ["-petgran_A_pc_type", "redundant"]),
]
THREE_D = CONFIGURATIONS[:3]        # (each rank's whole 3D factor would not be a fair fourth)


def mpi_traffic(prefix, ranks):
    """(messages, MB) sent per rank to the other ranks, point to point and
    inside collectives: the mean over the ranks of Open MPI's monitoring
    (``pml_monitoring``: PETSc's, MUMPS's and mpi4py's traffic alike)."""
    messages = megabytes = 0.0
    for rank in range(ranks):
        with open(f"{prefix}.{rank}.prof") as handle:
            for line in handle:
                kind, *fields = line.split("\t")
                if kind in ("E", "C") and fields[0] != fields[1]:        # source, destination
                    megabytes += float(fields[2].split()[0]) / 2 ** 20 / ranks
                    messages += float(fields[3].split()[0]) / ranks
    return messages, megabytes


def run(out, label, ranks, opts):
    """One ``petgran run`` of the mesh ``label``; its figures."""
    case, setting = MESHES[label]
    directory = os.path.join(out, "runs", f"{label.replace(' ', '-').lower()}-{ranks}")
    monitoring = directory + ".mpi"
    command = [sys.executable, "-m", "petgran.cli", "run", case, "--out", directory, "--set", setting, *opts]
    if ranks > 1:
        command = ["mpiexec", "-n", str(ranks), "--mca", "pml_monitoring_enable", "1", "--mca",
                   "pml_monitoring_enable_output", "3", "--mca", "pml_monitoring_filename", monitoring] + command
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, env={**os.environ, **MPI_ENV})
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed: {done.stderr.strip() or done.stdout.strip()}")
    with open(os.path.join(directory, "summary.json")) as handle:
        summary = json.load(handle)
    timings = summary["timings"]
    messages, megabytes = mpi_traffic(monitoring, ranks) if ranks > 1 else (0.0, 0.0)
    return {"wall": wall, **{k: timings[k] for k in ("assembly", "setup", "solve")}, "messages": messages,
            "mpi_mb": megabytes, "cells": summary["mesh"]["cells"],
            **{f"assembly_{k}": v for k, v in timings["assembly_parts"].items()},
            "rest": wall - sum(timings[k] for k in ("assembly", "setup", "solve")),
            "peak_mb": max(summary["memory"]["peak_mb_per_rank"]),
            "peak_mb_per_rank": summary["memory"]["peak_mb_per_rank"],
            "products": summary["solver"]["delassus_products"],
            "residual": summary["solver"]["stopping_residual"],
            "velocity_dofs": summary["mesh"]["velocity_dofs"], "pc": summary["solver"].get("pc_type")}


def median_row(samples):
    row = dict(samples[0])
    for key in ("wall", "assembly", *PARTS, "setup", "solve", "rest", "peak_mb", "messages", "mpi_mb"):
        row[key] = statistics.median(s[key] for s in samples)
    row["walls"] = [s["wall"] for s in samples]
    return row


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="bench/parallel")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--three-d-h", type=float, default=0.19)
    args = parser.parse_args()
    MESHES[f"3D h {args.three_d_h:g}"] = ("cases/silo_3d.toml", f"mesh.h={args.three_d_h}")
    plan = [("2D Mesh 3", CONFIGURATIONS, 1 if args.quick else args.repeats)]
    if not args.quick:
        plan += [("2D Mesh 4", CONFIGURATIONS, args.repeats), (f"3D h {args.three_d_h:g}", THREE_D, 1)]
    rows = []
    for label, configurations, repeats in plan:
        samples = {name: [] for name, _, _ in configurations}
        for _ in range(repeats):                       # interleaved: the machine's drift hits all alike
            for name, ranks, opts in configurations:
                samples[name].append(run(args.out, label, ranks, opts))
                last = samples[name][-1]
                print(f"{label} {name:40s} wall {last['wall']:7.2f} s  peak {last['peak_mb']:6.0f} MB  "
                      f"products {last['products']}", flush=True)
        serial = median_row(samples[configurations[0][0]])
        for name, ranks, opts in configurations:
            row = median_row(samples[name])
            row.update(mesh=label, configuration=name, ranks=ranks, options=" ".join(opts), repeats=repeats,
                       speed_up=serial["wall"] / row["wall"], memory_ratio=row["peak_mb"] / serial["peak_mb"])
            rows.append(row)
    os.makedirs(args.out, exist_ok=True)
    where = machine()
    lines = [f"# Serial against two ranks: the creeping silo at FB < 1e-2\n",
             f"Machine: {where['cpu']}, {where['cores']} cores; `python scripts/parallel.py --out {args.out}"
             f"{' --quick' if args.quick else f' --repeats {args.repeats}'}` (`make bench-parallel`).  2D: "
             f"medians of {plan[0][2]} interleaved runs; 3D: one run each.  Wall: the whole process, from the "
             "outside; rest: start-up, fields and output.  Peak: the largest resident set of the run's ranks.  "
             "MPI: the messages and MB each rank sends to the other over the run, point to point and inside "
             "collectives (Open MPI's `pml_monitoring`: PETSc's, MUMPS's and petgran's own traffic).\n",
             "Assembly: mesh (rank 0) + distribution (the DMPlex of the whole mesh on rank 0, PT-Scotch, the "
             "migration) + cells (scikit-fem on each rank's cells) + system (numbering, Dirichlet elimination, "
             "the PETSc matrices from the owned rows).\n",
             "| mesh | cells | velocity dofs | run | wall (s) | assembly (mesh + distribution + cells + system) | "
             "set-up | solve | rest | peak per rank (MB) | MPI per rank: messages, MB | speed-up | "
             "memory / serial | products | FB |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['mesh']} | {r['cells']} | {r['velocity_dofs']} | {r['configuration']} | {r['wall']:.2f} | "
                     f"{r['assembly']:.2f} ({' + '.join(f'{r[p]:.2f}' for p in PARTS)}) | {r['setup']:.2f} | "
                     f"{r['solve']:.2f} | {r['rest']:.2f} | {r['peak_mb']:.0f} | {r['messages']:.0f}, "
                     f"{r['mpi_mb']:.1f} | {r['speed_up']:.2f} | {r['memory_ratio']:.2f} | {r['products']} | "
                     f"{r['residual']:.2e} |")
    with open(os.path.join(args.out, "parallel.md"), "w") as handle:
        handle.write("\n".join(lines) + "\n")
    with open(os.path.join(args.out, "parallel.json"), "w") as handle:
        json.dump({"machine": where, "rows": rows}, handle, indent=2)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
