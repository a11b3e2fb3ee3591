"""The flow-past-a-cylinder channel (gmsh, read back through meshio) and the
reader of gmsh files: boundaries, area, local sizes, determinism, inputs."""
import math

import numpy as np
import pytest

from petgran import meshes
from petgran.errors import InputError
from petgran.io import case as cases
from petgran.meshes.cylinder import cylinder_channel
from petgran.meshes.gmsh_file import read_msh

LENGTH, WIDTH, DIAMETER, CENTER = 4.0, 1.0, 0.25, 2.0
H_MIN, H_MAX, GRADING = DIAMETER / 20, 0.05, 0.3


@pytest.fixture(scope="module")
def channel():
    pytest.importorskip("gmsh")
    return cylinder_channel()


def _edges(mesh):
    """(length, distance of the midpoint to the circle) of every facet."""
    ends = mesh.p[:, mesh.facets]
    x, y = ends.mean(axis=1)
    return np.linalg.norm(ends[:, 1] - ends[:, 0], axis=0), np.hypot(x - CENTER, y) - DIAMETER / 2


def _area(mesh):
    p, t = mesh.p, mesh.t
    e1, e2 = p[:, t[1]] - p[:, t[0]], p[:, t[2]] - p[:, t[0]]
    return np.abs(0.5 * (e1[0] * e2[1] - e1[1] * e2[0])).sum()


def test_named_boundaries_cover_the_boundary_once(channel):
    assert set(channel.boundaries) == {"inlet", "outlet", "walls", "cylinder"}
    named = np.concatenate(list(channel.boundaries.values()))
    assert len(named) == len(channel.boundary_facets())
    assert np.array_equal(np.sort(named), np.sort(channel.boundary_facets()))
    x, y = channel.p[:, channel.facets]
    where = {"inlet": (x == 0).all(axis=0), "outlet": (x == LENGTH).all(axis=0),
             "walls": (np.abs(y) == WIDTH / 2).all(axis=0),
             "cylinder": (np.abs(np.hypot(x - CENTER, y) - DIAMETER / 2) < 1e-9).all(axis=0)}
    for name, facets in channel.boundaries.items():
        assert where[name][facets].all(), name


def test_area_is_the_channel_minus_the_inscribed_polygon(channel):
    # the cylinder's facets bound a polygon star-shaped about the centre
    a, b = (channel.p[:, channel.facets[i, channel.boundaries["cylinder"]]] - [[CENTER], [0.0]] for i in (0, 1))
    polygon = 0.5 * np.abs(a[0] * b[1] - a[1] * b[0]).sum()
    assert _area(channel) == pytest.approx(LENGTH * WIDTH - polygon, rel=1e-12)
    disk = math.pi * DIAMETER ** 2 / 4
    assert 0 < disk - polygon <= math.pi * (1.5 * H_MIN) ** 2 / 6
    assert np.array_equal(np.unique(channel.t), np.arange(channel.nvertices))    # no orphan
    assert (np.diff(channel.t, axis=0) > 0).all()                               # skfem's sorted triangles


def test_size_graded_from_the_cylinder(channel):
    length, distance = _edges(channel)
    on_circle = length[channel.boundaries["cylinder"]]
    assert len(on_circle) >= math.pi * DIAMETER / (1.5 * H_MIN)
    assert 0.8 * H_MIN <= on_circle.min() and on_circle.max() <= 1.2 * H_MIN
    near = distance <= H_MIN
    far = distance >= (H_MAX - H_MIN) / GRADING + H_MAX
    assert near.sum() > 100 and far.sum() > 1000
    assert 0.5 * H_MIN <= length[near].min() and length[near].max() <= 1.5 * H_MIN
    assert 0.5 * H_MAX <= length[far].min() and length[far].max() <= 1.5 * H_MAX
    assert 2000 <= channel.nvertices <= 6000


def test_reproducible_and_caller_session_kept():
    gmsh = pytest.importorskip("gmsh")
    arguments = {"length": 2.0, "center": 0.6, "h_max": 0.1}
    first = cylinder_channel(**arguments)
    gmsh.initialize(readConfigFiles=False, interruptible=False)
    try:
        gmsh.model.add("caller")
        second = cylinder_channel(**arguments)
        assert gmsh.model.getCurrent() == "caller"
    finally:
        gmsh.finalize()
    assert np.array_equal(first.p, second.p) and np.array_equal(first.t, second.t)
    assert first.boundaries.keys() == second.boundaries.keys()
    for name in first.boundaries:
        assert np.array_equal(first.boundaries[name], second.boundaries[name])


# unit square, four triangles about its centre (node 5), node 6 used by none
SQUARE = """$MeshFormat
2.2 0 8
$EndMeshFormat
$PhysicalNames
3
1 1 "left"
1 2 "others"
2 1 "grains"
$EndPhysicalNames
$Nodes
6
1 0 0 0
2 1 0 0
3 1 1 0
4 0 1 0
5 0.5 0.5 {z}
6 9 9 0
$EndNodes
$Elements
{count}
{elements}$EndElements
"""
LINES = ["1 1 2 1 1 4 1", "2 1 2 2 2 1 2", "3 1 2 2 2 2 3", "4 1 2 2 2 3 4"]
TRIANGLES = ["5 2 2 1 1 1 2 5", "6 2 2 1 1 2 3 5", "7 2 2 1 1 3 4 5", "8 2 2 1 1 4 1 5"]


def _square(tmp_path, lines=LINES, triangles=TRIANGLES, z=0):
    path = tmp_path / "square.msh"
    elements = lines + triangles
    path.write_text(SQUARE.format(z=z, count=len(elements), elements="".join(e + "\n" for e in elements)))
    return path


def test_read_msh_hand_written_square(tmp_path):
    # physical tag 1 names both a curve and a surface group: told apart by dimension
    mesh = read_msh(_square(tmp_path))
    assert mesh.p.shape == (2, 5) and mesh.t.shape == (3, 4)
    assert _area(mesh) == pytest.approx(1.0, rel=1e-14)
    assert {k: len(v) for k, v in mesh.boundaries.items()} == {"left": 1, "others": 3}
    x, _ = mesh.p[:, mesh.facets[:, mesh.boundaries["left"]]]
    assert (x == 0).all()
    assert np.array_equal(np.sort(np.concatenate(list(mesh.boundaries.values()))), mesh.boundary_facets())


def test_gmsh_kind_through_a_case_file(tmp_path):
    square = _square(tmp_path)
    path = tmp_path / "case.toml"
    path.write_text(f'[mesh]\nkind = "gmsh"\nfile = "{square.as_posix()}"\n')
    case = cases.load(path)
    assert case["mesh"] == {"kind": "gmsh", "file": square.as_posix()}
    assert set(meshes.build(case["mesh"]).boundaries) == {"left", "others"}
    for bad in ("", 3):
        with pytest.raises(InputError, match="non-empty string"):
            meshes.check_value("gmsh", "file", bad)
    with pytest.raises(InputError, match="mesh.file"):
        meshes.build({"kind": "gmsh"})


FORMATS = ((2.2, 0), (2.2, 1), (4.1, 0), (4.1, 1))       # (version, binary)


def test_read_msh_gmsh_written(tmp_path):
    """A gmsh-written file, 2.2 and 4.1, ASCII and binary, with a curve in two physical groups."""
    gmsh = pytest.importorskip("gmsh")
    gmsh.initialize(readConfigFiles=False, interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("square")
        gmsh.model.occ.addRectangle(0, 0, 0, 1, 1)
        gmsh.model.occ.synchronize()
        curves = [tag for _, tag in gmsh.model.getEntities(1)]
        gmsh.model.addPhysicalGroup(1, curves[:1], name="first")
        gmsh.model.addPhysicalGroup(1, curves, name="all")
        gmsh.model.addPhysicalGroup(2, [1], name="grains")
        gmsh.option.setNumber("Mesh.MeshSizeMax", 0.25)
        gmsh.model.mesh.generate(2)
        for version, binary in FORMATS:
            gmsh.option.setNumber("Mesh.MshFileVersion", version)
            gmsh.option.setNumber("Mesh.Binary", binary)
            gmsh.write(str(tmp_path / f"square{version}-{binary}.msh"))
        nodes = gmsh.model.mesh.getNodes()[0].size
    finally:
        gmsh.finalize()
    first, *others = (read_msh(tmp_path / f"square{version}-{binary}.msh") for version, binary in FORMATS)
    assert first.nvertices == nodes
    for mesh in others:                                      # ASCII: coordinates to 16 digits
        assert np.allclose(first.p, mesh.p, rtol=0, atol=1e-15) and np.array_equal(first.t, mesh.t)
    for mesh in (first, *others):
        assert np.array_equal(mesh.boundaries["all"], mesh.boundary_facets())
        assert 0 < len(mesh.boundaries["first"]) < len(mesh.boundaries["all"])
        assert np.isin(mesh.boundaries["first"], mesh.boundaries["all"]).all()


@pytest.mark.parametrize("change, message", [
    ({"lines": ["1 1 2 1 1 1 3"]}, "left"),       # the diagonal is split at the centre
    ({"lines": ["1 1 2 1 1 1 6"]}, "left"),       # ends at the node of no triangle
    ({"triangles": []}, "no triangles"),
    ({"z": 0.25}, "planar"),
])
def test_read_msh_bad_file(tmp_path, change, message):
    path = _square(tmp_path, **change)
    with pytest.raises(InputError, match=message) as error:
        read_msh(path)
    assert str(path) in str(error.value) and "\n" not in str(error.value)


def test_read_msh_missing_or_not_gmsh(tmp_path):
    with pytest.raises(InputError, match="not found"):
        meshes.build({"kind": "gmsh", "file": str(tmp_path / "nowhere.msh")})
    path = tmp_path / "text.msh"
    path.write_text("not a mesh\n")
    with pytest.raises(InputError, match="cannot be read"):
        read_msh(path)


@pytest.mark.parametrize("arguments", [
    {"diameter": 1.0},
    {"diameter": 1.5},
    {"h_min": 0.06, "h_max": 0.05},
    {"h_min": 0.07, "h_max": 0.1},        # above diameter/4
    {"center": 0.1},
    {"center": 3.9},
    {"length": -4.0},
    {"grading": 0.0},
    {"h_max": float("inf")},
    {"width": "1"},
    {"diameter": True},
])
def test_bad_input_raises_a_one_line_input_error(arguments):
    with pytest.raises(InputError) as error:
        cylinder_channel(**arguments)
    assert "\n" not in str(error.value)
