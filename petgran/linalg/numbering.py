"""The global numbering of a rank's discretisation, and PETSc objects assembled from it.

Each rank discretises its own cells (:mod:`.partition`) with scikit-fem; a
:class:`Numbering` maps that local discretisation's velocity dofs and
constraint points to global indices: velocity dofs through a PetscSection on
the DM (d dofs per Lagrange node, on the vertices, edges and cells that carry
them, each owned by the rank the DM's point SF names), constraint points of
discontinuous stresses with their cells (owned, contiguous), those of
continuous stresses with their vertices.  Matrices and loads are summed over
the ranks by sending the rows a rank assembled but does not own to their
owner (only the partition's interface travels); a rank reads the values of
its dofs, owned or not, through one scatter.
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from petsc4py import PETSc

from ..errors import InputError

ENTITIES = ("nodal", "facet", "edge", "interior")     # scikit-fem's dof-carrying entities


def _check_size(n, what):
    if n > np.iinfo(PETSc.IntType).max:
        raise InputError(f"{n} {what} need PETSc built with 64-bit indices")


def _section_offsets(dmesh, counts, order=None):
    """Global offsets of the points carrying ``counts`` dofs ([(points, count)]),
    through a PetscSection (its points numbered in ``order``) and the DM's point
    SF; owned = offset ≥ 0 in PETSc's global section, a ghost's offset read
    from −(offset + 1)."""
    dm = dmesh.dm
    section = PETSc.Section().create(comm=dmesh.comm)
    section.setChart(*dm.getChart())
    if order is not None:
        section.setPermutation(PETSc.IS().createGeneral(order.astype(PETSc.IntType), comm=PETSc.COMM_SELF))
    for points, count in counts:
        for p in points:
            section.setDof(p, count)
    section.setUp()
    global_section = section.createGlobalSection(dm.getPointSF())
    out = []
    for points, _ in counts:
        offsets = np.array([global_section.getOffset(p) for p in points], dtype=np.int64)
        out.append((np.where(offsets < 0, -(offsets + 1), offsets), offsets >= 0))
    section.destroy(), global_section.destroy()
    return out


def _ranges(n_owned, comm):
    """(start, end) of every rank's owned block, (size + 1,) boundaries."""
    counts = comm.tompi4py().allgather(int(n_owned))
    return np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)


@dataclass
class Numbering:
    """Local → global indices of a rank's velocity dofs and stress rows."""
    comm: PETSc.Comm
    dim: int
    stress_size: int
    velocity: np.ndarray         # global index of each local velocity dof
    velocity_owned: np.ndarray   # bool, per local dof
    velocity_ranges: np.ndarray  # (size + 1,) owned blocks
    points: np.ndarray           # global index of each local constraint point
    points_owned: np.ndarray
    point_ranges: np.ndarray
    vertices: np.ndarray         # global (PETSc) index of each local vertex
    vertices_owned: np.ndarray
    vertex_ranges: np.ndarray
    vertex_ids: np.ndarray       # the global mesh's index of each local vertex
    cell_ids: np.ndarray         # the global mesh's index of each local cell (all owned)
    domain_facets: np.ndarray    # local facets on the global mesh's boundary
    global_vertices: int
    global_cells: int

    @classmethod
    def build(cls, dmesh, disc):
        comm, basis = dmesh.comm, disc.basis
        carried = [(kind, getattr(basis, f"{kind}_dofs")) for kind in ENTITIES]
        carried = [(kind, dofs) for kind, dofs in carried if dofs.size]
        counts = [(dmesh.entity_points(kind), dofs.shape[0]) for kind, dofs in carried]
        offsets = _section_offsets(dmesh, counts, dmesh.slab_order())
        (vertices, vertices_owned), = _section_offsets(dmesh, [(dmesh.vertex_points, 1)])  # (a section of its own)
        velocity = np.empty(basis.N, dtype=np.int64)
        owned = np.empty(basis.N, dtype=bool)
        for (kind, dofs), (offset, mine) in zip(carried, offsets):
            velocity[dofs] = offset[None, :] + np.arange(dofs.shape[0])[:, None]
            owned[dofs] = mine[None, :]
        velocity_ranges = _ranges(owned.sum(), comm)
        if disc.pair.discontinuous:                # with their cells: all owned, in cell order
            point_ranges = _ranges(disc.n_points, comm)
            points = point_ranges[comm.getRank()] + np.arange(disc.n_points)
            points_owned = np.ones(disc.n_points, dtype=bool)
        else:                                      # continuous stresses: one point per vertex
            points, points_owned = vertices, vertices_owned
            point_ranges = _ranges(points_owned.sum(), comm)
        _check_size(velocity_ranges[-1], "velocity dofs")
        _check_size(point_ranges[-1] * disc.stress_size, "stress components")
        return cls(comm=comm, dim=disc.dim, stress_size=disc.stress_size, velocity=velocity,
                   velocity_owned=owned, velocity_ranges=velocity_ranges, points=points,
                   points_owned=points_owned, point_ranges=point_ranges, vertices=vertices,
                   vertices_owned=vertices_owned, vertex_ranges=_ranges(vertices_owned.sum(), comm),
                   vertex_ids=dmesh.vertex_ids, cell_ids=dmesh.cell_ids, domain_facets=dmesh.domain_facets,
                   global_vertices=dmesh.global_vertices,
                   global_cells=dmesh.global_cells)

    # -- index maps of the kinds of entries ------------------------------------------
    def indices(self, kind):
        """Global index of each local entry of ``kind``: "velocity" (dofs),
        "stress" (s components per point), "points" or "vertices"."""
        if kind == "stress":
            s = self.stress_size
            return (s * self.points[:, None] + np.arange(s)).ravel()
        return {"velocity": self.velocity, "points": self.points, "vertices": self.vertices}[kind]

    def owned(self, kind):
        if kind == "stress":
            return np.repeat(self.points_owned, self.stress_size)
        return {"velocity": self.velocity_owned, "points": self.points_owned, "vertices": self.vertices_owned}[kind]

    def ranges(self, kind):
        if kind == "stress":
            return self.stress_size * self.point_ranges
        return {"velocity": self.velocity_ranges, "points": self.point_ranges, "vertices": self.vertex_ranges}[kind]

    def sizes(self, kind):
        """(owned, global) sizes of a distributed vector of ``kind``."""
        ranges, rank = self.ranges(kind), self.comm.getRank()
        return int(ranges[rank + 1] - ranges[rank]), int(ranges[-1])

    # -- PETSc objects -----------------------------------------------------------------
    def to_owners(self, kind, rows, *columns):
        """Send the entries (rows[i], columns[0][i], ...) whose global row another
        rank owns to it; returns this rank's entries (its own and those received)."""
        ranges = self.ranges(kind)
        rank, size = self.comm.getRank(), self.comm.getSize()
        if size == 1:
            return (rows, *columns)
        owner = np.searchsorted(ranges, rows, side="right") - 1
        mine = owner == rank
        outgoing = [[] if r == rank else [a[owner == r] for a in (rows, *columns)] for r in range(size)]
        del owner
        incoming = [part for part in self.comm.tompi4py().alltoall(outgoing) if part]
        del outgoing
        # (one copy of this rank's own entries, the bulk: no second one by concatenating)
        return tuple(np.concatenate([a[mine]] + [p[i] for p in incoming]) if incoming else a[mine]
                     for i, a in enumerate((rows, *columns)))

    def matrix(self, local, rows, cols):
        """The distributed AIJ sum over the ranks of their local matrices
        (scipy, local numbering); ``rows``, ``cols``: "velocity" or "stress"."""
        coo = local.tocoo()
        (n_local, n), start = self.sizes(rows), self.ranges(rows)[self.comm.getRank()]
        m_local, m = self.sizes(cols)
        index = PETSc.IntType                 # (the global sizes are checked to fit it)
        r, c, v = self.to_owners(rows, self.indices(rows).astype(index)[coo.row],
                                 self.indices(cols).astype(index)[coo.col], coo.data)
        del coo
        r -= index(start)
        csr = sp.csr_matrix((v, (r, c)), shape=(n_local, m))
        del r, c, v
        csr.sum_duplicates()            # (and sorts each row's columns, as PETSc wants)
        _check_size(csr.nnz, "nonzeros on one rank")
        wrapper = PETSc.Mat().createAIJWithArrays(
            size=((n_local, n), (m_local, m)), comm=self.comm,
            csr=(csr.indptr.astype(PETSc.IntType), csr.indices.astype(PETSc.IntType), csr.data))
        if rows == cols == "velocity":
            wrapper.setBlockSize(self.dim)     # (BoomerAMG's nodal coarsening)
        if self.comm.getSize() > 1:            # MPIAIJ copies the arrays
            return wrapper
        mat = wrapper.duplicate(copy=True)     # SeqAIJ wraps them: the matrix must own its memory
        wrapper.destroy()
        return mat

    def assemble_vector(self, kind, values=None, add=True):
        """A distributed Vec of ``kind`` from this rank's local values: summed
        over the ranks (``add``, an assembled load) or inserted (values the
        ranks agree on); zero without values."""
        n_local, n = self.sizes(kind)
        vec = PETSc.Vec().createMPI((n_local, n), comm=self.comm)
        vec.setBlockSize({"velocity": self.dim, "stress": self.stress_size}.get(kind, 1))
        vec.set(0.0)
        if values is not None:
            mode = PETSc.InsertMode.ADD_VALUES if add else PETSc.InsertMode.INSERT_VALUES
            vec.setValues(self.indices(kind).astype(PETSc.IntType), np.asarray(values, dtype=float), addv=mode)
            vec.assemble()
        return vec

    # -- what the problem reads and writes ------------------------------------------
    def vector(self, values, kind):
        """A distributed Vec holding local values the ranks agree on (a velocity, a λ)."""
        return self.assemble_vector(kind, values, add=False)

    def local_points(self, values):
        """Owned entries of a local per-point array (weights, μ, ...)."""
        return self.owned_values(values, "points")

    def local_values(self, vec, kind):
        """The values of this rank's local entries of ``kind``, owned or not, in
        its scikit-fem numbering (one scatter)."""
        index = PETSc.IS().createGeneral(self.indices(kind).astype(PETSc.IntType), comm=PETSc.COMM_SELF)
        out = PETSc.Vec().createSeq(index.getSize(), comm=PETSc.COMM_SELF)
        scatter = PETSc.Scatter().create(vec, index, out, None)
        scatter.scatter(vec, out, addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        values = out.array.copy()
        for obj in (scatter, out, index):
            obj.destroy()
        return values

    def reduce(self, value, op):
        """A number of this rank's cells combined over the ranks: op "sum", "max" or "min"."""
        from mpi4py import MPI
        return self.comm.tompi4py().allreduce(value, op={"sum": MPI.SUM, "max": MPI.MAX, "min": MPI.MIN}[op])

    def vertex_sum(self, values):
        """Per local vertex, the sum over the ranks of ``values`` (n_vertices, c)."""
        values = np.asarray(values, dtype=float)
        columns = [self.local_values(self.assemble_vector("vertices", values[:, c]), "vertices")
                   for c in range(values.shape[1])]
        return np.stack(columns, axis=1)

    def in_global_order(self, values, where):
        """Per-vertex or per-cell values (``where``) of every rank in the whole
        mesh's order, on every rank (a check's, not the output's: that is
        :meth:`file_block`)."""
        ids, mine = self._written(where)
        parts = self.comm.tompi4py().allgather((ids[mine], np.asarray(values)[mine]))
        out = np.empty((self._count(where), *parts[0][1].shape[1:]), dtype=parts[0][1].dtype)
        for index, value in parts:
            out[index] = value
        return out

    def file_block(self, values, where):
        """(start, block, shape): this rank's contiguous block of per-vertex or
        per-cell ``values`` in the whole mesh's order (the ranks split that
        order evenly; one PETSc scatter), for a parallel write."""
        ids, mine = self._written(where)
        values = np.asarray(values, dtype=float)[mine]
        tail = values.shape[1:]
        width = int(np.prod(tail, dtype=int))
        n, rank, size = self._count(where), self.comm.getRank(), self.comm.getSize()
        counts = np.full(size, n // size) + (np.arange(size) < n % size)
        start = int(counts[:rank].sum())
        source = PETSc.Vec().createMPI((values.size, n * width), comm=self.comm)
        target = PETSc.Vec().createMPI((int(counts[rank]) * width, n * width), comm=self.comm)
        source.array[:] = values.ravel()
        first = source.getOwnershipRange()[0]
        frm = PETSc.IS().createGeneral(np.arange(first, first + values.size, dtype=PETSc.IntType), comm=self.comm)
        to = PETSc.IS().createGeneral((ids[mine][:, None] * width + np.arange(width)).ravel().astype(PETSc.IntType),
                                      comm=self.comm)
        scatter = PETSc.Scatter().create(source, frm, target, to)
        scatter.scatter(source, target, addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        block = target.array.reshape(-1, *tail).copy()
        for obj in (scatter, frm, to, source, target):
            obj.destroy()
        return start, block, (n, *tail)

    def _written(self, where):
        """The whole mesh's index of each local vertex or cell and which this rank writes."""
        if where == "vertices":
            return self.vertex_ids, self.vertices_owned
        return self.cell_ids, np.ones(len(self.cell_ids), dtype=bool)

    def _count(self, where):
        return self.global_vertices if where == "vertices" else self.global_cells

    def owned_values(self, values, kind):
        """This rank's owned entries of a local array, in global order."""
        owned = self.owned(kind)
        return np.asarray(values)[owned][np.argsort(self.indices(kind)[owned])]
