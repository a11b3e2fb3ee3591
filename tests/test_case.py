"""Case files (TOML) and ``--set`` overrides: loaded, defaulted, and refused
with an InputError that names the bad value where it enters."""
import numpy as np
import pytest

from petgran.io import case as cases
from petgran import meshes
from petgran.errors import InputError


def test_poiseuille_case_loads(poiseuille_path):
    case = cases.load(poiseuille_path)
    assert case["title"] == "Bingham plane Poiseuille"
    assert case["mesh"] == {"kind": "rectangle", "x": [-1.0, 0.0], "y": [-1.0, 1.0], "h": 0.0625}
    assert case["discretisation"]["element"] == "P2-P1d"
    assert case["rheology"] == {"mu": 0.0, "bi": 0.3, "re": 1.0, "bulk": 1.0}
    assert case["forcing"]["gravity"] == [1.0, 0.0]
    assert case["boundary"]["bottom"] == {"ux": 0.0, "uy": 0.0}
    assert case["boundary"]["left"] == {"uy": 0.0}
    assert set(case["boundary"]) == {"bottom", "top", "left", "right"}
    assert case["reference"]["kind"] == "poiseuille"
    assert case["solver"] == {"options": "", "residual": "alart_curnier", "tol": 1e-6}   # options filled in


def case_files():
    from conftest import CASES
    return sorted(CASES.glob("*.toml"))


@pytest.mark.parametrize("path", case_files(), ids=lambda p: p.name)
def test_every_case_file_loads_and_its_boundaries_are_on_its_mesh(path):
    case = cases.load(path)
    mesh = meshes.build(case["mesh"])
    assert set(case["boundary"]) <= set(mesh.boundaries)
    for name in case["boundary"]:
        assert len(mesh.boundaries[name]) > 0


def test_the_poiseuille_case_is_in_cases_dir(cases_dir, poiseuille_path):
    assert poiseuille_path.parent == cases_dir
    assert poiseuille_path in case_files()


def test_defaults_fill_missing_tables(tmp_path):
    path = tmp_path / "minimal.toml"
    path.write_text('[mesh]\nkind = "rectangle"\n')
    case = cases.load(path)
    assert case["discretisation"]["element"] == "P2-P1d"
    assert case["rheology"] == {"mu": 0.0, "bi": 0.0, "re": 1.0, "bulk": 1.0}
    assert case["forcing"]["gravity"] == [0.0, -1.0]
    assert case["boundary"] == {}
    # a partial table keeps the defaults of the keys it does not give
    path.write_text('[mesh]\nkind = "rectangle"\n[rheology]\nbi = 0.2\n')
    assert cases.load(path)["rheology"] == {"mu": 0.0, "bi": 0.2, "re": 1.0, "bulk": 1.0}


def test_rheology_integers_become_floats(poiseuille_path):
    case = cases.load(poiseuille_path, ["rheology.re=2"])
    assert case["rheology"]["re"] == 2.0 and isinstance(case["rheology"]["re"], float)


def test_defaults_are_not_shared_between_loads(poiseuille_path):
    first = cases.load(poiseuille_path)
    first["solver"]["options"] = "-changed"
    first["rheology"]["bi"] = 99.0
    second = cases.load(poiseuille_path)
    assert second["solver"]["options"] == "" and second["rheology"]["bi"] == 0.3
    assert cases.DEFAULTS["solver"]["options"] == ""


@pytest.mark.parametrize("assignment, table, key, value", [
    ("rheology.bi=0.45", "rheology", "bi", 0.45),
    ("rheology.re=3", "rheology", "re", 3.0),
    ("mesh.h=0.125", "mesh", "h", 0.125),
    ("mesh.jitter=0.2", "mesh", "jitter", 0.2),
    ('discretisation.element="P4-P1d"', "discretisation", "element", "P4-P1d"),
    ("discretisation.element=P1-P1", "discretisation", "element", "P1-P1"),   # bare word
    ("mesh.x=[-2.0, 0.5]", "mesh", "x", [-2.0, 0.5]),
    ("forcing.gravity=[0.6,-0.8]", "forcing", "gravity", [0.6, -0.8]),
    ('solver.options="-petgran_tol 1e-8 -petgran_inner_method spg"', "solver", "options",
     "-petgran_tol 1e-8 -petgran_inner_method spg"),
    ("reference.kind = poiseuille", "reference", "kind", "poiseuille"),      # spaces around =
])
def test_set_overrides(poiseuille_path, assignment, table, key, value):
    case = cases.load(poiseuille_path, [assignment])
    assert case[table][key] == value
    # everything else as in the file
    plain = cases.load(poiseuille_path)
    plain[table][key] = value
    assert case == plain


def test_set_overrides_nested_boundary_table(poiseuille_path):
    case = cases.load(poiseuille_path, ["boundary.top.ux=0.5", "boundary.inlet.uy=0"])
    assert case["boundary"]["top"] == {"ux": 0.5, "uy": 0.0}
    assert case["boundary"]["inlet"] == {"uy": 0.0}


def test_later_set_wins(poiseuille_path):
    case = cases.load(poiseuille_path, ["rheology.bi=0.1", "rheology.bi=0.7"])
    assert case["rheology"]["bi"] == 0.7


def test_file_on_disk_is_not_modified(poiseuille_path):
    before = poiseuille_path.read_bytes()
    cases.load(poiseuille_path, ["rheology.bi=0.8", "mesh.h=0.5"])
    assert poiseuille_path.read_bytes() == before


BAD_OVERRIDES = {
    "unknown element pair": (['discretisation.element="P5-P1d"'], "P5-P1d"),
    "unknown key in a table": (["rheology.viscosity=1"], "viscosity"),
    "unknown key in a boundary": (["boundary.top.slip=1"], "slip"),
    "unknown mesh key": (["mesh.radius=1"], "radius"),
    "unknown table in --set": (["physics.g=1"], "physics"),
    "--set without a table": (["bi=0.3"], "bi"),
    "--set without =": (["rheology.bi"], "rheology.bi"),
    "negative mu": (["rheology.mu=-0.1"], "mu"),
    "negative bi": (["rheology.bi=-0.5"], "bi"),
    "zero re": (["rheology.re=0"], "re"),
    "negative re": (["rheology.re=-2"], "re"),
    "nan re": (["rheology.re=nan"], "re"),
    "1/Re = 0 without inertia": (["rheology.re=inf"], "needs inertia"),
    "negative bulk": (["rheology.bulk=-1"], "bulk"),
    "non-numeric bi": (['rheology.bi="high"'], "bi"),
    "boolean mu": (["rheology.mu=true"], "mu"),
    "unknown mesh kind": (['mesh.kind="disc"'], "disc"),
    "non-numeric boundary value": (['boundary.top.ux="fast"'], "ux"),
    "solver options not a string": (["solver.options=3"], "solver.options"),
}


@pytest.mark.parametrize("overrides, named", BAD_OVERRIDES.values(), ids=BAD_OVERRIDES.keys())
def test_bad_overrides_are_input_errors(poiseuille_path, overrides, named):
    with pytest.raises(InputError) as info:
        cases.load(poiseuille_path, overrides)
    assert named in str(info.value)
    assert "\n" not in str(info.value)


def test_input_error_is_a_value_error():
    """STYLE.md: a ValueError with a sentence a user understands."""
    assert issubclass(InputError, ValueError)


BAD_FILES = {
    "unknown top-level key": ('colour = "red"\n[mesh]\nkind = "rectangle"\n', "colour"),
    "unknown key in a table": ('[mesh]\nkind = "rectangle"\n[forcing]\ngravity = [0, 1]\nwind = 2\n', "wind"),
    "unknown element pair": ('[mesh]\nkind = "rectangle"\n[discretisation]\nelement = "Q2-Q1"\n', "Q2-Q1"),
    "unknown mesh kind": ('[mesh]\nkind = "sphere"\n', "sphere"),
    "no mesh kind": ('[mesh]\nh = 0.1\n', "mesh kind"),
    "no mesh": ('[rheology]\nbi = 0.3\n', "mesh"),
    "table given as a value": ('rheology = 3\n[mesh]\nkind = "rectangle"\n', "rheology"),
    "boundary value not a table": ('[mesh]\nkind = "rectangle"\n[boundary]\ntop = 0\n', "boundary.top"),
    "bad TOML": ('[mesh\nkind = "rectangle"\n', "not valid TOML"),
    "duplicate key": ('[mesh]\nkind = "rectangle"\nkind = "rectangle"\n', "not valid TOML"),
}


@pytest.mark.parametrize("text, named", BAD_FILES.values(), ids=BAD_FILES.keys())
def test_bad_case_files_are_input_errors(tmp_path, text, named):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        cases.load(path)
    assert named in str(info.value)


def test_missing_file_is_an_input_error(tmp_path):
    missing = tmp_path / "nowhere.toml"
    with pytest.raises(InputError, match="not found") as info:
        cases.load(missing)
    assert "nowhere.toml" in str(info.value)


def test_directory_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="directory"):
        cases.load(tmp_path)


@pytest.mark.parametrize("jitter", [-0.1, 0.31, 1.0])
def test_mesh_jitter_out_of_range_is_an_input_error(poiseuille_path, jitter):
    """The range is checked where the mesh is generated, before any solve."""
    case = cases.load(poiseuille_path, [f"mesh.jitter={jitter}"])
    with pytest.raises(InputError, match="jitter"):
        meshes.build(case["mesh"])


def signed_areas(mesh):
    a, b, c = (mesh.p[:, mesh.t[i]] for i in range(3))
    return 0.5 * ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))


@pytest.mark.parametrize("jitter", [0.0, 0.3])
def test_mesh_jitter_range_ends_are_accepted(poiseuille_path, jitter):
    """Up to the largest jitter no triangle flips or degenerates."""
    straight = meshes.build(cases.load(poiseuille_path, ["mesh.h=0.25"])["mesh"])
    case = cases.load(poiseuille_path, ["mesh.h=0.25", f"mesh.jitter={jitter}"])
    mesh = meshes.build(case["mesh"])
    assert mesh.p.shape[1] == 5 * 9
    np.testing.assert_array_equal(mesh.t, straight.t)
    ratio = signed_areas(mesh) / signed_areas(straight)
    assert ratio.min() > 0.05
    assert signed_areas(mesh).__abs__().sum() == pytest.approx(2.0, rel=1e-12)


def test_jittered_mesh_keeps_its_boundary_and_moves_interior(poiseuille_path):
    straight = meshes.build(cases.load(poiseuille_path, ["mesh.h=0.25"])["mesh"])
    jittered = meshes.build(cases.load(poiseuille_path, ["mesh.h=0.25", "mesh.jitter=0.2"])["mesh"])
    boundary = straight.boundary_nodes()
    assert (jittered.p[:, boundary] == straight.p[:, boundary]).all()
    moved = jittered.p - straight.p
    interior = [i for i in range(straight.p.shape[1]) if i not in set(boundary)]
    assert (abs(moved[:, interior]) > 0).all()
    assert abs(moved).max() <= 0.2 * 0.25 + 1e-15
    for name in ("left", "right", "bottom", "top"):
        np.testing.assert_array_equal(jittered.boundaries[name], straight.boundaries[name])


@pytest.mark.parametrize("overrides", [["mesh.h=-0.1"], ["mesh.h=5"], ["mesh.x=[0.0, -1.0]"],
                                       ['mesh.h="fine"']])
def test_bad_mesh_values_are_input_errors(poiseuille_path, overrides):
    with pytest.raises(InputError):
        meshes.build(cases.load(poiseuille_path, overrides)["mesh"])
