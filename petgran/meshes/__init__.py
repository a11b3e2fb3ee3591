"""Meshes of the scenes (scikit-fem, numpy; gmsh and meshio for the graded
ones and for a user's .msh file): each kind a generator whose annotated
keyword parameters are the keys of the case's ``[mesh]`` table."""
import inspect
import math

from ..errors import InputError
from .cylinder import cylinder_channel
from .generators import box, rectangle, silo, silo_slab
from .gmsh_file import gmsh_file
from .graded_silo import graded_silo

GENERATORS = {"rectangle": rectangle, "box": box, "silo": silo, "silo_slab": silo_slab, "graded_silo": graded_silo,
              "cylinder_channel": cylinder_channel, "gmsh": gmsh_file}


def parameters(kind):
    """{name: inspect.Parameter} of the generator of ``kind``."""
    if kind not in GENERATORS:
        raise InputError(f"unknown mesh kind {kind!r}; known kinds: {', '.join(sorted(GENERATORS))}")
    return dict(inspect.signature(GENERATORS[kind]).parameters)


def _finite(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def check_value(kind, name, value):
    """The value of ``[mesh] name`` converted to the generator's annotated type,
    or an InputError naming the key, the value and what is allowed."""
    annotation = parameters(kind)[name].annotation
    if annotation is float and _finite(value):
        return float(value)
    if annotation is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if annotation is tuple and isinstance(value, list) and len(value) == 2 and all(map(_finite, value)):
        return [float(v) for v in value]
    if annotation is str and isinstance(value, str) and value:
        return value
    wanted = {float: "a finite number", int: "an integer", tuple: "a list of 2 finite numbers",
              str: "a non-empty string"}[annotation]
    raise InputError(f"mesh.{name} must be {wanted}, got {value!r}")


def build(spec):
    """Mesh from the validated ``[mesh]`` table of a case: ``kind`` plus the
    generator's parameters."""
    spec = dict(spec)
    kind = spec.pop("kind", None)
    missing = [name for name, p in parameters(kind).items() if p.default is p.empty and name not in spec]
    if missing:
        raise InputError(f"mesh kind {kind!r} needs {', '.join('mesh.' + name for name in missing)}")
    return GENERATORS[kind](**spec)
