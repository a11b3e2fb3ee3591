"""Structured meshes of the scenes, generated from parameters, with named boundaries.

Only scikit-fem and numpy are used here (discretisation layer).  Each
parameter is annotated with its type: the case file is checked against it
(:mod:`petgran.meshes`).
"""
import numpy as np
from skfem import MeshTet, MeshTri

from ..errors import InputError


MAX_JITTER = 0.3   # keeps every triangle of the jittered grid positively oriented


def _divisions(length, h):
    n = int(round(length / h))
    if n < 1:
        raise InputError(f"mesh size h = {h} is larger than the domain ({length})")
    return n


def rectangle(x: tuple = (-1.0, 0.0), y: tuple = (-1.0, 1.0), h: float = 0.0625, jitter: float = 0.0,
              seed: int = 0):
    """Triangulation of [x0, x1] x [y0, y1] with boundaries ``left``,
    ``right``, ``bottom`` and ``top``.

    ``jitter`` in [0, 0.3] moves each interior vertex by a random offset of
    at most jitter·h per coordinate (seeded), so that no mesh line follows a
    yield surface by accident; 0 gives the structured mesh.
    """
    if not 0.0 <= jitter <= MAX_JITTER:
        raise InputError(f"mesh jitter must be in [0, {MAX_JITTER}], got {jitter}")
    (x0, x1), (y0, y1) = x, y
    if not (x1 > x0 and y1 > y0):
        raise InputError(f"rectangle needs x0 < x1 and y0 < y1, got x = {list(x)}, y = {list(y)}")
    if h <= 0:
        raise InputError(f"mesh size h must be positive, got {h}")
    nx, ny = _divisions(x1 - x0, h), _divisions(y1 - y0, h)
    mesh = MeshTri.init_tensor(np.linspace(x0, x1, nx + 1), np.linspace(y0, y1, ny + 1))
    tol = 1e-9 * max(x1 - x0, y1 - y0)
    if jitter > 0:
        p = mesh.p.copy()
        interior = np.ones(p.shape[1], dtype=bool)
        interior[mesh.boundary_nodes()] = False
        offsets = np.random.default_rng(seed).uniform(-1.0, 1.0, p.shape)
        spacing = np.array([[(x1 - x0) / nx], [(y1 - y0) / ny]])
        p[:, interior] += jitter * spacing * offsets[:, interior]
        mesh = MeshTri(p, mesh.t)
    return mesh.with_boundaries({
        "left": lambda p: np.abs(p[0] - x0) < tol,
        "right": lambda p: np.abs(p[0] - x1) < tol,
        "bottom": lambda p: np.abs(p[1] - y0) < tol,
        "top": lambda p: np.abs(p[1] - y1) < tol,
    })


def _grid(breaks, h):
    """Grid coordinates through every break point, spacing close to h."""
    pieces = [np.linspace(a, b, max(1, int(round((b - a) / h))) + 1)[:-1]
              for a, b in zip(breaks[:-1], breaks[1:])]
    return np.concatenate(pieces + [[breaks[-1]]])


def _silo_grid(width, height, outlet, extension, h):
    return _grid([0.0, outlet / 2, width], h), _grid([-extension, 0.0, height], h)


def _silo_vertices(width, height, outlet, extension, h):
    x, y = _silo_grid(width, height, outlet, extension, h)
    return len(x) * len(y) - np.sum(x > outlet / 2) * np.sum(y < 0)


def _silo_mesh(width, height, outlet, extension, h):
    x, y = _silo_grid(width, height, outlet, extension, h)
    box = MeshTri.init_tensor(x, y)
    centroids = box.p[:, box.t].mean(axis=1)
    return box.remove_elements(np.nonzero((centroids[1] < 0) & (centroids[0] > outlet / 2))[0])


def silo(width: float = 8.0, height: float = 8.0, outlet: float = 2.0, extension: float = 0.5,
         h: float = None, vertices: int = None):
    """Half-silo of Fig. 8: [0, width] x [0, height], an outlet of full width
    ``outlet`` at the bottom (x <= outlet/2 on the half-silo), extended below
    it by ``extension``.  Boundaries: ``axis`` (x = 0, symmetry), ``wall``
    (silo floor and side wall), ``top`` (free surface) and ``outlet`` (bottom
    and side of the extension).  Give either the mesh size ``h`` or a target
    number of ``vertices`` (the size is then chosen to come closest).
    """
    if not (width > outlet / 2 > 0 and height > 0 and extension > 0):
        raise InputError("silo needs width > outlet/2 > 0, height > 0 and extension > 0")
    if (h is None) == (vertices is None):
        raise InputError("silo mesh needs exactly one of h or vertices")
    if vertices is not None:
        if vertices < 16:
            raise InputError(f"silo mesh needs at least 16 vertices, got {vertices}")
        candidates = np.sqrt(width * height / vertices) * np.linspace(0.5, 1.5, 201)
        counts = [_silo_vertices(width, height, outlet, extension, c) for c in candidates]
        h = candidates[int(np.argmin(np.abs(np.array(counts) - vertices)))]
    elif h <= 0:
        raise InputError(f"mesh size h must be positive, got {h}")
    mesh = _silo_mesh(width, height, outlet, extension, h)
    tol = 1e-9 * max(width, height)
    half = outlet / 2
    return mesh.with_boundaries({
        "axis": lambda p: np.abs(p[0]) < tol,
        "wall": lambda p: ((np.abs(p[1]) < tol) & (p[0] > half)) | (np.abs(p[0] - width) < tol),
        "top": lambda p: np.abs(p[1] - height) < tol,
        "outlet": lambda p: (np.abs(p[1] + extension) < tol) | ((np.abs(p[0] - half) < tol) & (p[1] < 0)),
    })


def silo_slab(width: float = 8.0, height: float = 8.0, outlet: float = 2.0, extension: float = 0.5,
              depth: float = 1.0, h: float = 0.25):
    """Tetrahedra of the half-silo of :func:`silo` extruded along z over
    [0, depth] (six per cube of the structured grid): the 3D creeping silo.
    Boundaries as the silo's (``axis``, ``wall``, ``top``, ``outlet``) plus
    the planes ``back`` (z = 0) and ``front`` (z = depth)."""
    if not (width > outlet / 2 > 0 and height > 0 and extension > 0 and depth > 0):
        raise InputError("silo_slab needs width > outlet/2 > 0, height > 0, extension > 0 and depth > 0")
    if h <= 0:
        raise InputError(f"mesh size h must be positive, got {h}")
    x, y = _silo_grid(width, height, outlet, extension, h)
    block = MeshTet.init_tensor(x, y, np.linspace(0.0, depth, _divisions(depth, h) + 1))
    centroids = block.p[:, block.t].mean(axis=1)
    mesh = block.remove_elements(np.nonzero((centroids[1] < 0) & (centroids[0] > outlet / 2))[0])
    tol = 1e-9 * max(width, height, depth)
    half = outlet / 2
    return mesh.with_boundaries({
        "axis": lambda p: np.abs(p[0]) < tol,
        "wall": lambda p: ((np.abs(p[1]) < tol) & (p[0] > half)) | (np.abs(p[0] - width) < tol),
        "top": lambda p: np.abs(p[1] - height) < tol,
        "outlet": lambda p: (np.abs(p[1] + extension) < tol) | ((np.abs(p[0] - half) < tol) & (p[1] < 0)),
        "back": lambda p: np.abs(p[2]) < tol,
        "front": lambda p: np.abs(p[2] - depth) < tol,
    })


def box(x: tuple = (-1.0, 0.0), y: tuple = (-1.0, 1.0), z: tuple = (0.0, 0.5), h: float = 0.25):
    """Tetrahedra of [x0, x1] x [y0, y1] x [z0, z1] with boundaries ``left``,
    ``right`` (x), ``bottom``, ``top`` (y), ``back``, ``front`` (z)."""
    (x0, x1), (y0, y1), (z0, z1) = x, y, z
    if not (x1 > x0 and y1 > y0 and z1 > z0):
        raise InputError(f"box needs x0 < x1, y0 < y1 and z0 < z1, got x = {list(x)}, y = {list(y)}, z = {list(z)}")
    if h <= 0:
        raise InputError(f"mesh size h must be positive, got {h}")
    grids = [np.linspace(a, b, _divisions(b - a, h) + 1) for a, b in (x, y, z)]
    mesh = MeshTet.init_tensor(*grids)
    tol = 1e-9 * max(x1 - x0, y1 - y0, z1 - z0)
    faces = {"left": (0, x0), "right": (0, x1), "bottom": (1, y0), "top": (1, y1), "back": (2, z0), "front": (2, z1)}
    return mesh.with_boundaries({name: (lambda p, a=a, v=v: np.abs(p[a] - v) < tol) for name, (a, v) in faces.items()})
