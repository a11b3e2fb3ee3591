"""petgran: nonsmooth simulation of dense granular flows (Daviet & Bertails-Descoubes 2016)."""
import os

# One BLAS thread per process unless the user says otherwise: OpenBLAS
# threads spinning between numpy calls slow every CHOLMOD solve
# (bench/README.md), and MPI runs already use one rank per core.  Must be
# set before numpy is first imported.
for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    os.environ.setdefault(_name, "1")
# One PT-Scotch thread: with its threads the partition, hence a multi-rank
# run's rounding, changed from run to run, and a restart found another
# partition than its checkpoint's (bench/parallel/notes.md).
os.environ.setdefault("SCOTCH_PTHREAD_NUMBER", "1")

__version__ = "0.1.0"
