"""Serial against two ranks on the creeping silo: wall time split, memory per rank, velocity solvers.

    python scripts/parallel.py --out bench/parallel [--quick] [--repeats N]

Runs ``cases/silo_creeping.toml`` (Table 2, FB < 1e-2) on Meshes 3 and 4,
serially (CHOLMOD) and on two ranks with each two-rank velocity solver:
MUMPS's distributed Cholesky (its analysis on rank 0: Debian's MUMPS has no
parallel ordering) and CHOLMOD on every rank (PCREDUNDANT).  Every
configuration runs ``--repeats`` times, interleaved, and the medians are
reported: the whole run's wall time (the process, from the outside), its
assembly (mesh, distribution, local assembly, elimination), set-up
(factorisation, solver), solve and the rest (start-up, fields, output), the
peak resident memory of each rank, the Delassus products and the residual,
and the speed-up and memory ratio against the serial run.  Writes
OUT/parallel.md and OUT/parallel.json.
--quick: Mesh 3 only, one repeat.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import time

from petgran.io.output import machine

CASE = "cases/silo_creeping.toml"
MESHES = {3: 10403, 4: 41509}
MPI_ENV = {"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1"}
PARTS = ("assembly_mesh", "assembly_distribution", "assembly_cells", "assembly_system")
CONFIGURATIONS = [  # (name, ranks, options)
    ("serial, CHOLMOD (default)", 1, []),
    ("2 ranks, MUMPS distributed (default)", 2, []),
    ("2 ranks, CHOLMOD on each rank", 2, ["-petgran_A_pc_type", "redundant"]),
]


def run(out, mesh, ranks, opts):
    """One ``petgran run`` on ``mesh``; its figures."""
    directory = os.path.join(out, "runs", f"mesh{mesh}-{ranks}")
    command = [sys.executable, "-m", "petgran.cli", "run", CASE, "--out", directory,
               "--set", f"mesh.vertices={MESHES[mesh]}", *opts]
    if ranks > 1:
        command = ["mpiexec", "-n", str(ranks)] + command
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, env={**os.environ, **MPI_ENV})
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed: {done.stderr.strip() or done.stdout.strip()}")
    with open(os.path.join(directory, "summary.json")) as handle:
        summary = json.load(handle)
    timings = summary["timings"]
    return {"wall": wall, **{k: timings[k] for k in ("assembly", "setup", "solve")},
            **{f"assembly_{k}": v for k, v in timings["assembly_parts"].items()},
            "rest": wall - sum(timings[k] for k in ("assembly", "setup", "solve")),
            "peak_mb": max(summary["memory"]["peak_mb_per_rank"]),
            "peak_mb_per_rank": summary["memory"]["peak_mb_per_rank"],
            "products": summary["solver"]["delassus_products"],
            "residual": summary["solver"]["stopping_residual"],
            "velocity_dofs": summary["mesh"]["velocity_dofs"], "pc": summary["solver"].get("pc_type")}


def median_row(samples):
    row = dict(samples[0])
    for key in ("wall", "assembly", *PARTS, "setup", "solve", "rest", "peak_mb"):
        row[key] = statistics.median(s[key] for s in samples)
    row["walls"] = [s["wall"] for s in samples]
    return row


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="bench/parallel")
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    meshes = [3] if args.quick else list(MESHES)
    repeats = 1 if args.quick else args.repeats
    rows = []
    for mesh in meshes:
        samples = {name: [] for name, _, _ in CONFIGURATIONS}
        for _ in range(repeats):                       # interleaved: the machine's drift hits all alike
            for name, ranks, opts in CONFIGURATIONS:
                samples[name].append(run(args.out, mesh, ranks, opts))
                last = samples[name][-1]
                print(f"Mesh {mesh} {name:40s} wall {last['wall']:6.2f} s  peak {last['peak_mb']:6.0f} MB  "
                      f"products {last['products']}", flush=True)
        serial = median_row(samples[CONFIGURATIONS[0][0]])
        for name, ranks, opts in CONFIGURATIONS:
            row = median_row(samples[name])
            row.update(mesh=mesh, configuration=name, ranks=ranks, options=" ".join(opts),
                       speed_up=serial["wall"] / row["wall"], memory_ratio=row["peak_mb"] / serial["peak_mb"])
            rows.append(row)
    os.makedirs(args.out, exist_ok=True)
    where = machine()
    lines = [f"# Serial against two ranks: the creeping silo at FB < 1e-2\n",
             f"Machine: {where['cpu']}, {where['cores']} cores; `python scripts/parallel.py --out {args.out}"
             f"{' --quick' if args.quick else ''} --repeats {repeats}` (`make bench-parallel`).  Medians of "
             f"{repeats} interleaved runs.  Wall: the whole process, from the outside; rest: start-up, fields "
             "and output.  Peak: the largest resident set of the run's ranks.\n",
             "Assembly: mesh (rank 0) + distribution (the DMPlex of the whole mesh on rank 0, PT-Scotch, the "
             "migration) + cells (scikit-fem on each rank's cells) + system (numbering, Dirichlet elimination, "
             "the PETSc matrices from the owned rows).\n",
             "| mesh | velocity dofs | run | wall (s) | assembly (mesh + distribution + cells + system) | set-up | "
             "solve | rest | peak per rank (MB) | speed-up | memory / serial | products | FB |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['mesh']} | {r['velocity_dofs']} | {r['configuration']} | {r['wall']:.2f} | "
                     f"{r['assembly']:.2f} ({' + '.join(f'{r[p]:.2f}' for p in PARTS)}) | {r['setup']:.2f} | "
                     f"{r['solve']:.2f} | {r['rest']:.2f} | "
                     f"{r['peak_mb']:.0f} | {r['speed_up']:.2f} | {r['memory_ratio']:.2f} | {r['products']} | "
                     f"{r['residual']:.2e} |")
    with open(os.path.join(args.out, "parallel.md"), "w") as handle:
        handle.write("\n".join(lines) + "\n")
    with open(os.path.join(args.out, "parallel.json"), "w") as handle:
        json.dump({"machine": where, "repeats": repeats, "rows": rows}, handle, indent=2)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
