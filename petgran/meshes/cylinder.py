"""Channel with a circular obstacle: the flow past a cylinder of Daviet &
Bertails-Descoubes (2016) §6.3, meshed by gmsh with a size graded from the
cylinder.

The channel is [0, length] x [-width/2, width/2], the flow along +x, a disk
of diameter ``diameter`` centred at (center, 0) removed.  gmsh (PyPI
``gmsh``, optional, imported by the function) meshes it with the
deterministic options of :mod:`petgran.meshes.graded_silo`, writes a .msh
file (format 4.1) into a temporary directory, and :func:`read_msh` reads it
back through meshio, so that this mesh and a user's own gmsh mesh
(``kind = "gmsh"``) take the same road to scikit-fem.
"""
import math
import os
import tempfile

from ..errors import InputError
from .gmsh_file import read_msh
from .graded_silo import _OPTIONS, _check_finite, _gmsh_model

_WRITE_OPTIONS = {"Mesh.MshFileVersion": 4.1, "Mesh.Binary": 0}


def _validated(length, width, diameter, center, h_min, h_max, grading):
    """(center, h_min) with their defaults, or an InputError."""
    given = {"length": length, "width": width, "diameter": diameter, "center": center,
             "h_min": h_min, "h_max": h_max, "grading": grading}
    _check_finite("cylinder channel", given, ("center", "h_min"))
    center = length / 2 if center is None else center
    h_min = diameter / 20 if h_min is None else h_min
    for name, value in {**given, "center": center, "h_min": h_min}.items():
        if value <= 0:
            raise InputError(f"cylinder channel {name} must be positive, got {value}")
    if diameter >= width:
        raise InputError(f"cylinder channel needs diameter < width, got diameter = {diameter}, width = {width}")
    if not (center - diameter / 2 > 0 and center + diameter / 2 < length):
        raise InputError(f"cylinder channel: the cylinder [{center - diameter / 2:g}, {center + diameter / 2:g}] "
                         f"(center -+ diameter/2) must lie inside the channel [0, {length:g}]")
    if h_min > h_max:
        raise InputError(f"cylinder channel needs h_min <= h_max, got h_min = {h_min}, h_max = {h_max}")
    if h_min > diameter / 4:
        raise InputError(f"cylinder channel h_min = {h_min} does not resolve the cylinder: it must not "
                         f"exceed diameter/4 = {diameter / 4}")
    return center, h_min


def cylinder_channel(length: float = 4.0, width: float = 1.0, diameter: float = 0.25, center: float = None,
                     h_min: float = None, h_max: float = 0.05, grading: float = 0.3):
    """Channel [0, length] x [-width/2, width/2] minus the disk of ``diameter``
    centred at (center, 0) (default center = length/2), with the boundaries
    ``inlet`` (x = 0), ``outlet`` (x = length), ``walls`` (y = -+width/2) and
    ``cylinder``.

    The mesh size is ``h_min`` (default diameter/20) on the circle, growing
    as h_min + grading * (distance to the circle) up to ``h_max``.  The circle
    is meshed as a polygon inscribed in it (straight-sided triangles: the area
    is short of the disk's by about pi h_min^2 / 6).  The same arguments give
    the same arrays.
    """
    center, h_min = _validated(length, width, diameter, center, h_min, h_max, grading)
    radius, half = diameter / 2, width / 2

    def size(dim, tag, x, y, z, lc):
        distance = max(math.hypot(x - center, y) - radius, 0.0)
        return min(h_max, h_min + grading * distance)

    with tempfile.TemporaryDirectory(prefix="petgran_cylinder_") as folder:
        file = os.path.join(folder, "cylinder_channel.msh")
        with _gmsh_model("cylinder_channel", {**_OPTIONS, **_WRITE_OPTIONS}) as gmsh:
            geo = gmsh.model.geo
            corners = [geo.addPoint(x, y, 0.0) for x, y in
                       [(0.0, -half), (length, -half), (length, half), (0.0, half)]]
            bottom, outlet, top, inlet = [geo.addLine(a, b) for a, b in zip(corners, corners[1:] + corners[:1])]
            middle = geo.addPoint(center, 0.0, 0.0)
            rim = [geo.addPoint(center + radius * math.cos(a), radius * math.sin(a), 0.0)
                   for a in (0.0, math.pi / 2, math.pi, 3 * math.pi / 2)]
            arcs = [geo.addCircleArc(a, middle, b) for a, b in zip(rim, rim[1:] + rim[:1])]
            surface = geo.addPlaneSurface([geo.addCurveLoop([bottom, outlet, top, inlet]), geo.addCurveLoop(arcs)])
            geo.synchronize()
            for name, curves in {"inlet": [inlet], "outlet": [outlet], "walls": [bottom, top],
                                 "cylinder": arcs}.items():
                gmsh.model.addPhysicalGroup(1, curves, name=name)
            gmsh.model.addPhysicalGroup(2, [surface], name="grains")
            gmsh.model.mesh.setSizeCallback(size)
            gmsh.model.mesh.generate(2)
            gmsh.write(file)
        return read_msh(file)
