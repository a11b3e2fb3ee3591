"""A planar gmsh mesh (.msh, read by meshio) as a scikit-fem MeshTri whose
boundaries are the mesh's named physical groups of line elements.

This is how a user brings a mesh of their own (``[mesh] kind = "gmsh"``,
``file = "my.msh"``) and how :func:`petgran.meshes.cylinder.cylinder_channel`
hands over what gmsh wrote.  Formats 2.2 and 4.1, ASCII or binary, first-order
elements: meshio gives a 4.1 file's groups as ``cell_sets`` (an element may be
in several groups) and a 2.2 file's as the ``gmsh:physical`` tag of each
element (gmsh writes an element once per group it is in).
"""
import pathlib

import meshio
import meshio.gmsh
import numpy as np
from skfem import MeshTri

from ..errors import InputError


# the element type petgran reads, by dimension of the physical group
_CELL_TYPES = {1: "line", 2: "triangle"}


def _group_cells(msh, name, tag, dim, path):
    """The nodes of the elements of the ``dim``-dimensional physical group ``name``."""
    cell_type, chosen = _CELL_TYPES[dim], []
    for k, block in enumerate(msh.cells):
        if block.dim != dim:             # 2.2: a line and a surface group may share a tag
            continue
        if name in msh.cell_sets:
            rows = np.asarray(msh.cell_sets[name][k], dtype=np.int64)
        else:
            rows = np.flatnonzero(msh.cell_data["gmsh:physical"][k] == tag)
        if len(rows) and block.type != cell_type:
            raise InputError(f"{path}: physical group {name!r} has {block.type} elements, "
                             f"petgran reads first-order triangles and lines only")
        chosen.append(block.data[rows])
    return np.concatenate(chosen).astype(np.int64) if chosen else np.empty((0, dim + 1), dtype=np.int64)


def read_msh(path):
    """MeshTri of the triangles of a gmsh file: those of its 2D physical groups
    (all of them if it has none), nodes used by no triangle dropped, each
    triangle's vertices sorted (skfem's default, which P3/P4 edge dofs need).
    Each 1D physical group becomes the boundary of its name, its line
    elements looked up among the mesh's facets.  A relative ``path`` is
    relative to the current working directory.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise InputError(f"gmsh mesh file {str(path)!r} not found (from {pathlib.Path.cwd()})")
    try:
        msh = meshio.gmsh.read(str(path))    # meshio.read would sys.exit on a bad file
    except (meshio.ReadError, ValueError, KeyError, IndexError) as err:
        raise InputError(f"{path} cannot be read as a gmsh mesh ({err!r})") from None

    groups = {dim: {name: tag for name, (tag, d) in msh.field_data.items() if d == dim} for dim in (1, 2)}
    if groups[2]:
        triangles = np.concatenate([_group_cells(msh, name, tag, 2, path)
                                    for name, tag in groups[2].items()])
        triangles = np.unique(np.sort(triangles, axis=1), axis=0)   # one copy of a triangle in two groups
    else:
        triangles = np.concatenate([b.data for b in msh.cells if b.type == "triangle"] or [np.empty((0, 3))])
    if len(triangles) == 0:
        raise InputError(f"{path} has no triangles: petgran needs a 2D mesh of first-order triangles")

    used, t = np.unique(triangles.astype(np.int64), return_inverse=True)
    xyz = np.asarray(msh.points, dtype=float)[used]
    if xyz.shape[1] > 2 and np.any(xyz[:, 2] != 0):
        raise InputError(f"{path} is not a planar mesh: its nodes have z from {xyz[:, 2].min():g} "
                         f"to {xyz[:, 2].max():g}, petgran needs z = 0")
    mesh = MeshTri(np.ascontiguousarray(xyz[:, :2].T), np.ascontiguousarray(t.reshape(-1, 3).T))

    # line elements -> facet indices, by the key (lower, upper vertex)
    n = mesh.nvertices
    facets = mesh.facets.astype(np.int64)
    facet_keys = facets[0] * n + facets[1]
    facet_order = np.argsort(facet_keys)
    sorted_keys = facet_keys[facet_order]
    boundaries = {}
    for name, tag in groups[1].items():
        lines = _group_cells(msh, name, tag, 1, path)
        ends = np.minimum(np.searchsorted(used, lines), n - 1)
        keys = ends.min(axis=1) * n + ends.max(axis=1)
        found = np.minimum(np.searchsorted(sorted_keys, keys), len(sorted_keys) - 1)
        bad = (used[ends] != lines).any(axis=1) | (sorted_keys[found] != keys)
        if bad.any():
            a, b = np.asarray(msh.points)[lines[np.argmax(bad)], :2]
            raise InputError(f"{path}: the line ({a[0]:g}, {a[1]:g})-({b[0]:g}, {b[1]:g}) of boundary "
                             f"{name!r} is not an edge of the triangles")
        boundaries[name] = np.unique(facet_order[found])
    return mesh.with_boundaries(boundaries)


def gmsh_file(file: str):
    """Mesh kind ``gmsh``: :func:`read_msh` of ``file``."""
    return read_msh(file)
