"""Where a creeping run's memory goes, rank by rank: resident set, live heap and peak after each stage.

    [mpiexec -n 2] python scripts/memory_stages.py [--set key=value ...]

Runs ``cases/silo_creeping.toml`` (``--set mesh.vertices=41509``: Mesh 4)
through its stages — start-up, the distributed system (mesh, distribution,
assembly), the solver's set-up (the factorisation), the solve — and prints,
per rank and stage, the resident set (VmRSS), the live heap (glibc's
mallinfo2: what numpy, scipy and PETSc hold now) and the peak resident set
so far (what the summary's memory.peak_mb_per_rank reports).  The gap
between resident and live is the libraries and the interpreter, plus the
heap the allocator keeps after freeing (bench/parallel/notes.md).
"""
import argparse
import ctypes
import resource

import petgran  # noqa: F401  (before numpy and PETSc: one BLAS thread)
from petsc4py import PETSc

from petgran.io import case as cases
from petgran.problems import creeping
from petgran.rheology import kernels


class _MallInfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in
                ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks",
                 "keepcost")]


def figures():
    """(resident, live heap, peak resident) in MB."""
    with open("/proc/self/status") as status:
        resident = next(float(line.split()[1]) for line in status if line.startswith("VmRSS")) / 1024
    libc = ctypes.CDLL("libc.so.6")
    libc.mallinfo2.restype = _MallInfo2
    info = libc.mallinfo2()
    return resident, (info.uordblks + info.hblkhd) / 2 ** 20, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    comm = PETSc.COMM_WORLD.tompi4py()
    rows = []

    def stage(name):
        rows.append((name, *figures()))

    stage("start-up")
    case = cases.load("cases/silo_creeping.toml", args.set)
    kernels.compile_all()
    stage("kernels compiled")
    disc, numbering, system = creeping.distribute_case(case)
    stage("distributed system")
    problem = creeping.CreepingProblem(disc, system, case["rheology"], numbering=numbering)
    stage("set-up")
    problem.solve()
    stage("solve")
    problem.destroy(), system.destroy()
    gathered = comm.gather(rows)
    for rank, table in enumerate(gathered or []):
        for name, resident, live, peak in table:
            print(f"rank {rank}  {name:20s} resident {resident:7.0f} MB  live heap {live:7.0f} MB  "
                  f"peak {peak:7.0f} MB")


if __name__ == "__main__":
    main()
