"""Meshes of the scenes, generated from parameters, with named boundaries.

Only scikit-fem and numpy are used here (discretisation layer).
"""
import numpy as np
from skfem import MeshTri

from .errors import InputError


def _divisions(length, h):
    n = int(round(length / h))
    if n < 1:
        raise InputError(f"mesh size h = {h} is larger than the domain ({length})")
    return n


def rectangle(x=(-1.0, 0.0), y=(-1.0, 1.0), h=0.0625):
    """Structured triangulation of [x0, x1] x [y0, y1] with boundaries
    ``left``, ``right``, ``bottom`` and ``top``."""
    (x0, x1), (y0, y1) = x, y
    if not (x1 > x0 and y1 > y0):
        raise InputError(f"rectangle needs x0 < x1 and y0 < y1, got x = {list(x)}, y = {list(y)}")
    if h <= 0:
        raise InputError(f"mesh size h must be positive, got {h}")
    nx, ny = _divisions(x1 - x0, h), _divisions(y1 - y0, h)
    mesh = MeshTri.init_tensor(np.linspace(x0, x1, nx + 1), np.linspace(y0, y1, ny + 1))
    tol = 1e-9 * max(x1 - x0, y1 - y0)
    return mesh.with_boundaries({
        "left": lambda p: np.abs(p[0] - x0) < tol,
        "right": lambda p: np.abs(p[0] - x1) < tol,
        "bottom": lambda p: np.abs(p[1] - y0) < tol,
        "top": lambda p: np.abs(p[1] - y1) < tol,
    })


GENERATORS = {"rectangle": rectangle}


def build(spec):
    """Mesh from the ``[mesh]`` table of a case: ``kind`` plus the generator's
    parameters."""
    spec = dict(spec)
    kind = spec.pop("kind", None)
    if kind not in GENERATORS:
        raise InputError(f"unknown mesh kind {kind!r}; known kinds: {', '.join(sorted(GENERATORS))}")
    try:
        return GENERATORS[kind](**spec)
    except TypeError as err:
        raise InputError(f"mesh kind {kind!r}: {err}") from None
