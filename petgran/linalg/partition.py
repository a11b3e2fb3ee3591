"""The distributed mesh: a PETSc DMPlex partitioned over the ranks, and each
rank's own cells as a scikit-fem mesh.

The global mesh exists on rank 0 only (its generator runs there): it becomes
a DMPlex with one label per named boundary on its faces, and PETSc's
partitioner (PT-Scotch by default, ``-petscpartitioner_type``) moves each
cell, with its closure and labels, to the rank that owns it.  Each rank then
builds a scikit-fem mesh of its cells, numbered in the order of the global
mesh (vertices and cells sorted by their global index, so that an edge shared
by two ranks has the same orientation on both: the dofs of P3 and P4 edges
match), with its part of each named boundary and of the domain's boundary (its
facets on the global mesh's boundary, not those it shares with another
rank).  On one rank that mesh is the global mesh itself, numbered as it was.
"""
from dataclasses import dataclass

import numpy as np
from petsc4py import PETSc

from ..errors import InputError

_LABEL = "petgran boundary "          # + name: the faces of a named boundary
_DOMAIN = "petgran domain boundary"   # the faces of the global mesh's boundary


@dataclass
class DistributedMesh:
    comm: PETSc.Comm
    dm: PETSc.DMPlex
    tables: dict               # depth → vertex sets of the DM points (_vertex_table)
    mesh: object               # this rank's cells, a scikit-fem mesh with its boundaries
    vertex_points: np.ndarray  # DM point of each local vertex
    cell_points: np.ndarray    # DM point of each local cell
    vertex_ids: np.ndarray     # the global mesh's index of each local vertex
    cell_ids: np.ndarray       # the global mesh's index of each local cell
    domain_facets: np.ndarray  # local facets on the global mesh's boundary
    global_vertices: int
    global_cells: int

    @property
    def dim(self):
        return self.mesh.dim()

    def entity_points(self, kind):
        """DM points of the local scikit-fem entities of ``kind`` ("nodal",
        "facet", "edge", "interior"), in scikit-fem's order."""
        if kind == "nodal":
            return self.vertex_points
        if kind == "interior":
            return self.cell_points
        entities = self.mesh.facets if kind == "facet" else self.mesh.edges
        return _points_of(self.dm, self.vertex_points, entities, self.tables)

    def slab_order(self):
        """The DM's points sorted along the longest extent of the rank's cells
        (by the centroid of their vertices, then the other axes): the order of
        the owned dofs, which keeps a factorisation's fill near the old slab
        numbering's (bench/parallel/notes.md)."""
        dm = self.dm
        start, end = dm.getChart()
        v0 = dm.getDepthStratum(0)[0]
        xyz = dm.getCoordinatesLocal().array.reshape(-1, self.dim)
        centre = np.empty((end - start, self.dim))
        for depth in range(self.dim + 1):
            p0, p1 = dm.getDepthStratum(depth)
            vertices = np.arange(p0, p1)[:, None] if depth == 0 else _vertex_table(dm, depth, self.tables)
            centre[p0 - start:p1 - start] = xyz[vertices - v0].mean(axis=1)
        extent = xyz.max(axis=0, initial=0.0) - xyz.min(axis=0, initial=0.0) if len(xyz) else np.zeros(self.dim)
        return start + np.lexsort(tuple(centre[:, a] for a in np.argsort(extent)))

    def destroy(self):
        self.dm.destroy()


def _vertex_table(dm, depth, cache):
    """The vertices (DM points, sorted) of every point of ``depth``: (n, depth + 1),
    row i for point start + i (cones read once per point; the simplices' vertex
    sets are the distinct vertices of their faces)."""
    if depth not in cache:
        start, end = dm.getDepthStratum(depth)
        cones = np.array([dm.getCone(p) for p in range(start, end)], dtype=np.int64).reshape(end - start, -1)
        if depth == 1:
            cache[depth] = np.sort(cones, axis=1)
        else:
            below, faces = dm.getDepthStratum(depth - 1)[0], _vertex_table(dm, depth - 1, cache)
            rows = np.sort(faces[cones - below].reshape(end - start, -1), axis=1)
            distinct = np.ones(rows.shape, dtype=bool)
            distinct[:, 1:] = rows[:, 1:] != rows[:, :-1]
            cache[depth] = rows[distinct].reshape(end - start, depth + 1)
    return cache[depth]


def _points_of(dm, vertex_points, entities, cache):
    """DM points of the scikit-fem entities given by their vertices (k, n):
    the points of depth k − 1 whose vertex sets they are."""
    k = entities.shape[0]
    if entities.shape[1] == 0:
        return np.zeros(0, dtype=np.int64)
    start = dm.getDepthStratum(k - 1)[0]
    keys = _vertex_table(dm, k - 1, cache)
    wanted = np.sort(vertex_points[entities].T, axis=1)
    # a row of k vertex points as one integer (base^k < 2^63 for the meshes of one rank)
    base = int(max(keys.max(initial=0), wanted.max(initial=0))) + 1
    key_codes = np.ravel_multi_index(keys.T, (base,) * k)
    wanted_codes = np.ravel_multi_index(wanted.T, (base,) * k)
    order = np.argsort(key_codes)
    found = np.minimum(np.searchsorted(key_codes[order], wanted_codes), len(order) - 1)
    if len(order) == 0 or np.any(key_codes[order][found] != wanted_codes):
        raise RuntimeError("a mesh entity has no point in the distributed mesh")
    return start + order[found]


def _label_boundaries(dm, mesh, names, cache):
    """On rank 0: one DM label per named boundary, holding its faces."""
    n_cells = mesh.t.shape[1]
    vertex_points = np.arange(mesh.p.shape[1]) + n_cells      # createFromCellList's numbering
    for name in names:
        facets = mesh.facets[:, mesh.boundaries[name]]
        faces = _points_of(dm, vertex_points, facets, cache).astype(PETSc.IntType)
        dm.getLabel(_LABEL + name).setStratumIS(1, PETSc.IS().createGeneral(faces, comm=PETSc.COMM_SELF))


def _original_ids(dm, sf, n_roots):
    """The point number on rank 0 before the distribution of each local point
    (cell c → c, vertex v → n_cells + v), carried by the migration SF."""
    from mpi4py import MPI
    start, end = dm.getChart()
    if sf is None:
        return np.arange(end - start)
    leaves = np.full(end - start, -1, dtype=PETSc.IntType)
    roots = np.arange(n_roots, dtype=PETSc.IntType)
    unit = MPI.INT if PETSc.IntType == np.int32 else MPI.INT64_T
    sf.bcastBegin(unit, roots, leaves, MPI.REPLACE)
    sf.bcastEnd(unit, roots, leaves, MPI.REPLACE)
    return leaves.astype(np.int64)


def distribute(mesh, comm=None):
    """The DistributedMesh of ``mesh`` (the global scikit-fem mesh on rank 0,
    ignored elsewhere)."""
    comm = comm or PETSc.COMM_WORLD
    mpi = comm.tompi4py()
    rank = comm.getRank()
    header = (mesh.dim(), type(mesh), sorted(mesh.boundaries or {}), mesh.p.shape[1], mesh.t.shape[1]) \
        if rank == 0 else None
    d, mesh_type, names, n_vertices, n_cells = mpi.bcast(header)
    if n_cells > np.iinfo(PETSc.IntType).max // (d + 1):
        raise InputError(f"a mesh of {n_cells} cells needs PETSc built with 64-bit indices")
    cells = mesh.t.T.astype(PETSc.IntType) if rank == 0 else np.zeros((0, d + 1), dtype=PETSc.IntType)
    coords = mesh.p.T.astype(float) if rank == 0 else np.zeros((0, d))
    dm = PETSc.DMPlex().createFromCellList(d, cells, coords, interpolate=True, comm=comm)
    cache = {}
    for name in names:
        dm.createLabel(_LABEL + name)
    if rank == 0:
        _label_boundaries(dm, mesh, names, cache)
    dm.createLabel(_DOMAIN)
    dm.markBoundaryFaces(_DOMAIN, 1)               # (before the distribution: the interfaces are not marked)
    sf, n_roots = None, dm.getChart()[1]
    if comm.getSize() > 1:
        partitioner = dm.getPartitioner()
        partitioner.setType(PETSc.Partitioner.Type.PTSCOTCH)
        partitioner.setFromOptions()
        sf = dm.distribute()
        cache = {}
    ids = _original_ids(dm, sf, n_roots)
    if sf is not None:
        sf.destroy()
    c0, c1 = dm.getHeightStratum(0)
    v0, v1 = dm.getDepthStratum(0)
    cell_points = np.arange(c0, c1)[np.argsort(ids[c0:c1], kind="stable")]
    vertex_points = np.arange(v0, v1)[np.argsort(ids[v0:v1], kind="stable")]
    local_vertex = np.full(v1 - v0, -1)
    local_vertex[vertex_points - v0] = np.arange(len(vertex_points))
    t = local_vertex[_vertex_table(dm, d, cache)[cell_points - c0] - v0].T
    xyz = dm.getCoordinatesLocal().array.reshape(-1, d)       # the vertices in DM order
    local = mesh_type(np.ascontiguousarray(xyz[vertex_points - v0].T), np.ascontiguousarray(t))
    facet_points = _points_of(dm, vertex_points, local.facets, cache)
    boundaries = {name: _labelled(dm, _LABEL + name, facet_points) for name in names}
    local = local.with_boundaries(boundaries) if boundaries else local
    return DistributedMesh(comm=comm, dm=dm, tables=cache, mesh=local, vertex_points=vertex_points,
                           cell_points=cell_points, vertex_ids=ids[vertex_points] - n_cells, cell_ids=ids[cell_points],
                           domain_facets=_labelled(dm, _DOMAIN, facet_points), global_vertices=n_vertices,
                           global_cells=n_cells)


def _labelled(dm, name, facet_points):
    """The local facets (indices into ``facet_points``, their DM points) in the label ``name``."""
    label = dm.getLabel(name)
    faces = label.getStratumIS(1).getIndices() if label.getStratumSize(1) else []   # (an empty stratum has no IS)
    return np.flatnonzero(np.isin(facet_points, faces))
