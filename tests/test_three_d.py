"""Three dimensions (issue 18, item 5, serial part): tetrahedra for P1-P1,
P2-P1 and P2-P1d, the box mesh, and the Bingham plane Poiseuille flow in a
slab against the 2D closed form."""
import meshio
import numpy as np
import pytest

from conftest import CASES
from petgran.errors import InputError
from petgran.io import case as cases
from petgran.meshes import build
from petgran.problems.creeping import solve_creeping
from petgran.fem import reference
from petgran.run import run_case

SLAB = CASES / "poiseuille_3d.toml"


def slab(*overrides):
    return cases.load(SLAB, list(overrides))


def test_the_box_has_six_named_faces_of_tetrahedra():
    mesh = build({"kind": "box", "x": [0.0, 1.0], "y": [0.0, 2.0], "z": [0.0, 0.5], "h": 0.25})
    assert mesh.dim() == 3 and mesh.t.shape[0] == 4
    assert set(mesh.boundaries) == {"left", "right", "bottom", "top", "back", "front"}
    volume = np.abs(np.linalg.det(np.stack([mesh.p[:, mesh.t[i]] - mesh.p[:, mesh.t[0]] for i in (1, 2, 3)],
                                           axis=1).transpose(2, 0, 1))).sum() / 6
    assert np.isclose(volume, 1.0)


def test_the_silo_slab_is_the_half_silo_extruded():
    mesh = build({"kind": "silo_slab", "h": 0.5})
    assert mesh.dim() == 3 and mesh.t.shape == (4, 3096)
    assert set(mesh.boundaries) == {"axis", "wall", "top", "outlet", "back", "front"}
    volume = np.abs(np.linalg.det(np.stack([mesh.p[:, mesh.t[i]] - mesh.p[:, mesh.t[0]] for i in (1, 2, 3)],
                                           axis=1).transpose(2, 0, 1))).sum() / 6
    assert np.isclose(volume, 8.0 * 8.0 + 1.0 * 0.5)           # (depth 1: the silo and its outlet's extension)
    named = np.concatenate(list(mesh.boundaries.values()))
    assert len(named) == len(set(named)) == len(mesh.boundary_facets())   # each boundary face named once


@pytest.mark.parametrize("element, bound", [("P2-P1d", 1e-2), ("P2-P1", 3e-2), ("P1-P1", 6e-2)])
def test_slab_poiseuille_matches_the_closed_form(element, bound):
    """h = 0.25: P2-P1d 3.2e-3 (L∞, relative), P2-P1 1.3e-2, P1-P1 3.3e-2 (the 2D
    rectangle at the same h: 1.9e-3 for P2-P1d)."""
    solution = solve_creeping(slab(f'discretisation.element="{element}"'))
    assert solution.statistics["alart_curnier_residual"] < 1e-6
    errors = reference.errors("poiseuille", solution.disc.basis, solution.velocity, slab())
    assert errors["linf"] < bound


def test_slab_fields_are_written_on_tetrahedra(tmp_path):
    summary = run_case(slab(), str(tmp_path / "slab"))
    assert summary["errors"]["linf"] < 1e-2
    fields = meshio.read(tmp_path / "slab" / "fields.xdmf")
    assert fields.cells[0].type == "tetra"
    assert fields.point_data["velocity"].shape[1] == 3


def test_elements_missing_on_tetrahedra_are_refused_with_the_available_pairs():
    with pytest.raises(InputError, match="no P3 elements in 3D.*P2-P1d"):
        solve_creeping(slab('discretisation.element="P3-P2d"'))


def test_gravity_must_match_the_mesh_dimension():
    with pytest.raises(InputError, match="gravity needs 3 components"):
        solve_creeping(slab("forcing.gravity=[1.0, 0.0]"))


def test_a_degenerate_box_is_refused():
    with pytest.raises(InputError, match="box needs x0 < x1"):
        build({"kind": "box", "x": [1.0, 0.0], "y": [0.0, 1.0], "z": [0.0, 1.0], "h": 0.5})


def test_inertial_runs_say_they_are_2d():
    from petgran.problems.inertial import InertialProblem
    case = slab("time.dt=0.1", "time.final_time=0.2")
    with pytest.raises(InputError, match="inertial runs .* are 2D"):
        InertialProblem(case)
