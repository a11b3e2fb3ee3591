"""PETSc objects from a whole discretisation held on every rank (the time
stepper's and the rate-dependent viscosity's; creeping runs are distributed
from the mesh on, :mod:`.numbering`): velocity nodes and constraint points
are renumbered along the longest extent of the domain so that each rank owns
a contiguous slab, and each rank inserts only the rows it owns.
"""
from dataclasses import dataclass

import numpy as np
from numba import njit
from petsc4py import PETSc

from ..errors import InputError


def petsc_version():
    return ".".join(map(str, PETSc.Sys.getVersion()))


@njit(cache=True)
def _permute_csr(indptr, indices, data, rows, new_column, out_indptr, out_indices, out_data):
    """Rows ``rows`` (new → old) of a CSR matrix with column c renamed
    new_column[c], each row sorted by insertion (rows are short): PETSc's
    CSR input wants sorted rows (scipy's fancy indexing and sort are 6x
    slower, bench/README.md)."""
    pos = 0
    out_indptr[0] = 0
    for r in range(rows.shape[0]):
        start = pos
        for k in range(indptr[rows[r]], indptr[rows[r] + 1]):
            column, value, j = new_column[indices[k]], data[k], pos
            while j > start and out_indices[j - 1] > column:
                out_indices[j], out_data[j] = out_indices[j - 1], out_data[j - 1]
                j -= 1
            out_indices[j], out_data[j] = column, value
            pos += 1
        out_indptr[r + 1] = pos


def compile_kernels():
    """Compile the renumbering (or read it from numba's cache) on a 1x1 matrix,
    outside the timings of a run."""
    index, row = np.zeros(1, dtype=np.int32), np.ones(1)
    _permute_csr(np.array([0, 1], dtype=np.int32), index, row, index, index,
                 np.empty(2, dtype=np.int32), np.empty(1, dtype=np.int32), np.empty(1))


def _slab_order(coords):
    """Permutation (new -> old) sorting points along the longest extent."""
    extent = coords.max(axis=0) - coords.min(axis=0)
    axes = np.argsort(extent)            # lexsort: last key is primary
    return np.lexsort(tuple(coords[:, a] for a in axes))


def _ownership(n, comm):
    """Contiguous split of n items over the ranks of comm: (start, end)."""
    size, rank = comm.getSize(), comm.getRank()
    counts = np.full(size, n // size)
    counts[: n % size] += 1
    start = int(counts[:rank].sum())
    return start, start + int(counts[rank])


@dataclass
class Layout:
    """Numbering of velocity dofs and constraint points across ranks."""
    comm: PETSc.Comm
    dim: int
    stress_size: int
    dof_order: np.ndarray      # new -> old velocity dof
    point_order: np.ndarray    # new -> old constraint point
    nodes: tuple               # owned range of velocity nodes
    points: tuple              # owned range of constraint points

    @classmethod
    def build(cls, node_coords, point_coords, stress_size, comm=None):
        comm = comm or PETSc.COMM_WORLD
        d = node_coords.shape[1]
        node_order = _slab_order(node_coords)
        dof_order = (d * node_order[:, None] + np.arange(d)).ravel()
        return cls(comm=comm, dim=d, stress_size=stress_size, dof_order=dof_order,
                   point_order=_slab_order(point_coords),
                   nodes=_ownership(len(node_coords), comm),
                   points=_ownership(len(point_coords), comm))

    @property
    def dof_range(self):
        return self.dim * self.nodes[0], self.dim * self.nodes[1]

    @property
    def stress_range(self):
        return self.stress_size * self.points[0], self.stress_size * self.points[1]

    def stress_order(self):
        s = self.stress_size
        return (s * self.point_order[:, None] + np.arange(s)).ravel()

    def _sizes(self, kind):
        start, end = self.dof_range if kind == "velocity" else self.stress_range
        n = len(self.dof_order) if kind == "velocity" else self.stress_size * len(self.point_order)
        return (end - start, n), (start, end)

    def _order(self, kind):
        return self.dof_order if kind == "velocity" else self.stress_order()

    def matrix(self, csr, rows, cols):
        """Distributed AIJ from a replicated scipy CSR matrix; ``rows`` and
        ``cols`` are "velocity" or "stress"."""
        (nloc_r, n_r), (r0, r1) = self._sizes(rows)
        (nloc_c, n_c), _ = self._sizes(cols)
        csr = csr.tocsr()
        csr.sum_duplicates()
        if csr.nnz > np.iinfo(PETSc.IntType).max:      # the row pointer would wrap silently
            raise InputError(f"a matrix of {csr.nnz} nonzeros needs PETSc built with 64-bit indices")
        owned = self._order(rows)[r0:r1].astype(PETSc.IntType)
        new_column = np.empty(n_c, dtype=PETSc.IntType)
        new_column[self._order(cols)] = np.arange(n_c)
        indptr = np.zeros(len(owned) + 1, dtype=PETSc.IntType)
        np.cumsum(np.diff(csr.indptr)[owned], out=indptr[1:])
        indices, data = np.empty(indptr[-1], dtype=PETSc.IntType), np.empty(indptr[-1])
        _permute_csr(csr.indptr.astype(PETSc.IntType, copy=False),
                     csr.indices.astype(PETSc.IntType, copy=False),
                     csr.data, owned, new_column, indptr, indices, data)
        # wrapping the arrays and duplicating is one copy (PETSc's CSR insertion goes row
        # by row), and the matrix then owns its memory (a wrapper would outlive its
        # arrays in a factor that is destroyed later)
        wrapper = PETSc.Mat().createAIJWithArrays(size=((nloc_r, n_r), (nloc_c, n_c)),
                                                  csr=(indptr, indices, data), comm=self.comm)
        if rows == cols == "velocity":
            wrapper.setBlockSize(self.dim)     # (BoomerAMG's nodal coarsening; bsize= is ignored)
        mat = wrapper.duplicate(copy=True)
        wrapper.destroy()
        return mat

    def vector(self, values, kind):
        """Distributed Vec holding the owned part of a replicated array."""
        (nloc, n), (start, end) = self._sizes(kind)
        vec = PETSc.Vec().createMPI((nloc, n), comm=self.comm)
        vec.setBlockSize(self.dim if kind == "velocity" else self.stress_size)
        vec.array[:] = np.asarray(values)[self._order(kind)[start:end]]
        return vec

    def gather(self, vec, kind):
        """The whole vector in the original (scikit-fem) numbering, on every rank."""
        scatter, full = PETSc.Scatter.toAll(vec)
        scatter.scatter(vec, full, addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        out = np.empty(full.getSize())
        out[self._order(kind)] = full.array
        scatter.destroy(), full.destroy()
        return out

    def local_points(self, values):
        """Owned rows of a replicated per-point array (weights, μ, ...)."""
        start, end = self.points
        return np.asarray(values)[self.point_order[start:end]]
