"""Half-silo of Fig. 8 meshed by gmsh with a size graded from the outlet.

The silo discharge sweep (outlet D from 0.5 to 2) needs the outlet resolved
at about D/10, which the uniform :func:`petgran.meshes.generators.silo` pays
for over the whole 8 x 8 silo.  Here the size is ``h_min`` within ``radius``
of the outlet opening and grows linearly with the distance to it, at slope
``grading``, up to ``h_max`` in the bulk.

gmsh (PyPI ``gmsh``) is an optional dependency, imported by the function.  The
mesh is read from gmsh's memory (no file, nothing written anywhere, no
meshio): nodes, triangles, and the line elements of the curves making up
``axis``, ``wall``, ``top`` and ``outlet``, which become the scikit-fem
boundaries exactly as gmsh meshed them (no geometric test on facets).
"""
import contextlib
import math
import numbers

import numpy as np
from skfem import MeshTri

from ..errors import InputError

# what libgmsh (PyPI wheel) loads beyond the packages of `make setup`
_DEBIAN_LIBRARIES = "libglu1-mesa libgl1 libxcursor1 libxinerama1 libxft2"

# gmsh options that fix the result: one thread, fixed seed, Frontal-Delaunay,
# and the size taken from the callback alone (not from points or curvature).
_OPTIONS = {
    "General.Terminal": 0,
    "General.NumThreads": 1,
    "Mesh.RandomSeed": 1,
    "Mesh.Algorithm": 6,
    "Mesh.ElementOrder": 1,
    "Mesh.MeshSizeFromPoints": 0,
    "Mesh.MeshSizeFromCurvature": 0,
    "Mesh.MeshSizeExtendFromBoundary": 0,
}


@contextlib.contextmanager
def _gmsh_model(name, options=_OPTIONS):
    """gmsh (imported here: an optional dependency) with a model
    ``petgran_<name>`` of our own and ``options`` set.  In a caller's gmsh
    session the caller's model is made current again after it (the options
    stay set there); otherwise the session is ours and is finalised."""
    try:
        import gmsh
    except (ImportError, OSError) as err:   # OSError: a system library of libgmsh is missing
        raise ImportError(f"{name} needs gmsh ({err}): pip install gmsh, and on Debian 12 "
                          f"apt-get install {_DEBIAN_LIBRARIES}") from None
    own_session = not gmsh.isInitialized()
    if own_session:
        gmsh.initialize(readConfigFiles=False, interruptible=False)
    else:
        previous = gmsh.model.getCurrent()
    try:
        for option, value in options.items():
            gmsh.option.setNumber(option, value)
        gmsh.model.add(f"petgran_{name}")
        yield gmsh
    finally:
        if own_session:
            gmsh.finalize()
        else:
            gmsh.model.remove()
            gmsh.model.setCurrent(previous)


def _check_finite(label, given, optional):
    """An InputError naming the first value of ``given`` that is not a finite
    number (None is allowed for the names in ``optional``: a default)."""
    for name, value in given.items():
        if value is None and name in optional:
            continue
        if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
            raise InputError(f"{label} {name} must be a finite number, got {value!r}")


def _validated(width, height, outlet, extension, h_min, h_max, radius, grading):
    """(h_min, radius) with their defaults from the outlet, or an InputError."""
    given = {"width": width, "height": height, "outlet": outlet, "extension": extension,
             "h_min": h_min, "h_max": h_max, "radius": radius, "grading": grading}
    _check_finite("graded silo", given, ("h_min", "radius"))
    h_min = outlet / 10 if h_min is None else h_min
    radius = outlet if radius is None else radius
    for name, value in {**given, "h_min": h_min, "radius": radius}.items():
        if value < 0 or (value == 0 and name not in ("radius", "extension")):
            wanted = "non-negative" if name in ("radius", "extension") else "positive"
            raise InputError(f"graded silo {name} must be {wanted}, got {value}")
    if outlet / 2 >= width:
        raise InputError(f"graded silo needs outlet/2 < width, got outlet = {outlet}, width = {width}")
    if h_min > h_max:
        raise InputError(f"graded silo needs h_min <= h_max, got h_min = {h_min}, h_max = {h_max}")
    if h_min > outlet / 2 or (extension > 0 and h_min > extension):
        raise InputError(f"graded silo h_min = {h_min} does not resolve the outlet: it must not exceed "
                         f"outlet/2 = {outlet / 2} nor a non-zero extension ({extension})")
    if h_max > min(width, height):
        raise InputError(f"graded silo h_max = {h_max} is larger than the silo ({width} x {height})")
    return h_min, radius


def graded_silo(width: float = 8.0, height: float = 8.0, outlet: float = 1.0, extension: float = 0.5,
                h_min: float = None, h_max: float = 0.5, radius: float = None, grading: float = 0.2):
    """Half-silo [0, width] x [0, height] with an outlet of full width
    ``outlet`` (x <= outlet/2 on the half-silo) extended below by
    ``extension``, and the boundaries of :func:`petgran.meshes.generators.silo`:
    ``axis`` (x = 0), ``wall`` (floor and side wall), ``top`` (free surface)
    and ``outlet`` (bottom and side of the extension; with ``extension = 0``
    the opening in the floor itself).

    The mesh size is ``h_min`` (default outlet/10) within ``radius`` (default
    ``outlet``) of the outlet opening and in the extension, then
    h_min + grading * (distance - radius), capped at ``h_max``.  The same
    arguments give the same arrays.
    """
    h_min, radius = _validated(width, height, outlet, extension, h_min, h_max, radius, grading)
    half = outlet / 2

    def size(dim, tag, x, y, z, lc):
        # distance to the extension [0, half] x [-extension, 0], i.e. to the opening above it
        distance = math.hypot(max(x - half, 0.0), max(y, 0.0))
        return min(h_max, h_min + grading * max(distance - radius, 0.0))

    with _gmsh_model("graded_silo") as gmsh:
        geo = gmsh.model.geo
        corners = [(0.0, -extension), (half, -extension), (half, 0.0), (width, 0.0),
                   (width, height), (0.0, height)]
        extended = extension > 0
        if not extended:
            del corners[1]                        # the opening is the floor's first segment
        points = [geo.addPoint(x, y, 0.0) for x, y in corners]
        lines = [geo.addLine(a, b) for a, b in zip(points, points[1:] + points[:1])]
        surface = geo.addPlaneSurface([geo.addCurveLoop(lines)])
        geo.synchronize()
        opening = 2 if extended else 1
        groups = {"outlet": lines[:opening], "wall": lines[opening:opening + 2],
                  "top": lines[opening + 2:opening + 3], "axis": lines[opening + 3:]}
        gmsh.model.mesh.setSizeCallback(size)
        gmsh.model.mesh.generate(2)

        node_tags, coords, _ = gmsh.model.mesh.getNodes()
        _, _, triangles = gmsh.model.mesh.getElements(2, surface)
        edges = {name: np.concatenate([gmsh.model.mesh.getElements(1, curve)[2][0] for curve in curves])
                 for name, curves in groups.items()}

    # vertices: the nodes of the triangles, numbered in gmsh's tag order
    used, t = np.unique(np.asarray(triangles[0], dtype=np.int64), return_inverse=True)
    node_tags = np.asarray(node_tags, dtype=np.int64)
    order = np.argsort(node_tags)
    xyz = np.asarray(coords).reshape(-1, 3)[order[np.searchsorted(node_tags[order], used)]]
    # MeshTri sorts each triangle's vertices (skfem's default, as for the
    # uniform silo): P3/P4 edge dofs need every edge traversed low -> high
    mesh = MeshTri(np.ascontiguousarray(xyz[:, :2].T), np.ascontiguousarray(t.reshape(-1, 3).T))

    # boundary line elements -> facet indices, by the key (lower, upper vertex)
    n = mesh.nvertices
    facets = mesh.facets.astype(np.int64)
    facet_keys = facets[0] * n + facets[1]
    facet_order = np.argsort(facet_keys)
    boundaries = {}
    for name, nodes in edges.items():
        ends = np.searchsorted(used, np.asarray(nodes, dtype=np.int64)).reshape(-1, 2).T
        keys = ends.min(axis=0) * n + ends.max(axis=0)
        boundaries[name] = np.sort(facet_order[np.searchsorted(facet_keys[facet_order], keys)])
    return mesh.with_boundaries(boundaries)
