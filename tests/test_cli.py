"""The command line and the output contract (docs/architecture.md):

``petgran run CASE.toml [--set k=v ...] [--out DIR] [PETSc options]`` writes
fields.xdmf + fields.h5 + summary.json into DIR; bad input ends with one
line on stderr and exit status 2, a solver that does not converge with one
line and status 3, a PETSc failure with status 4 — never a traceback, and
nothing written unless the run succeeded.

Every run is a fresh process (PETSc reads its options once, at start).
"""
import json
import pathlib
import subprocess
import sys

import meshio
import numpy as np
import pytest

from conftest import POISEUILLE, subprocess_env

SMALL = ["--set", "mesh.h=0.25"]          # 4 x 8 cells: a run takes well under a second
CONTRACT = ("fields.xdmf", "fields.h5", "summary.json")
CONSOLE_SCRIPT = pathlib.Path(sys.executable).with_name("petgran")


def petgran(*args, cwd, console_script=False):
    """Run the command line in a subprocess; returns the CompletedProcess."""
    command = [str(CONSOLE_SCRIPT)] if console_script else [sys.executable, "-m", "petgran.cli"]
    env = subprocess_env()
    return subprocess.run(command + [str(a) for a in args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def assert_failed_cleanly(result, out, status, kind="error"):
    assert result.returncode == status, (result.returncode, result.stderr)
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(f"petgran: {kind}: "), lines[0]
    assert "Traceback" not in result.stderr + result.stdout
    assert_nothing_written(out)
    return lines[0]


def assert_nothing_written(out):
    """No fields; at most the summary of a failed run (converged: false)."""
    out = pathlib.Path(out)
    for name in ("fields.xdmf", "fields.h5"):
        assert not (out / name).exists(), name
    if (out / "summary.json").exists():
        assert json.loads((out / "summary.json").read_text())["solver"]["converged"] is False
    # no half-written staging directory left next to it either
    assert not list(out.parent.glob(".petgran-*"))


def write_case(path, text):
    path.write_text(text)
    return path


POISEUILLE_TEXT = POISEUILLE.read_text()

BAD_INPUTS = {
    # name: (arguments after "run", words the one line must contain)
    "unknown element pair": (lambda d: [POISEUILLE, *SMALL, "--set", "discretisation.element=P5-P1d"],
                             ["unknown element pair", "P5-P1d"]),
    "unknown top-level key": (lambda d: [write_case(d / "c.toml", 'colour = "red"\n' + POISEUILLE_TEXT), *SMALL],
                              ["unknown key", "colour"]),
    "unknown key in a table": (lambda d: [POISEUILLE, *SMALL, "--set", "rheology.viscosity=2"],
                               ["unknown key", "viscosity"]),
    "unknown key in a file table": (lambda d: [write_case(d / "c.toml", POISEUILLE_TEXT.replace(
        "bulk = 1.0", "bulk = 1.0\nviscosity = 2.0")), *SMALL], ["unknown key", "viscosity"]),
    "unknown table in --set": (lambda d: [POISEUILLE, *SMALL, "--set", "physics.g=1"], ["unknown key", "physics"]),
    "negative mu": (lambda d: [POISEUILLE, *SMALL, "--set", "rheology.mu=-0.2"], ["mu", "-0.2"]),
    "negative bi": (lambda d: [POISEUILLE, *SMALL, "--set", "rheology.bi=-0.3"], ["bi", "-0.3"]),
    "zero re": (lambda d: [POISEUILLE, *SMALL, "--set", "rheology.re=0"], ["re", "positive"]),
    "negative re": (lambda d: [POISEUILLE, *SMALL, "--set", "rheology.re=-1"], ["re", "positive"]),
    "missing file": (lambda d: [d / "absent.toml"], ["absent.toml", "not found"]),
    "bad TOML": (lambda d: [write_case(d / "c.toml", "[mesh\nkind = 1\n")], ["not valid TOML"]),
    "unknown mesh kind": (lambda d: [POISEUILLE, *SMALL, "--set", "mesh.kind=hexagon"], ["mesh kind", "hexagon"]),
    "mesh jitter out of range": (lambda d: [POISEUILLE, *SMALL, "--set", "mesh.jitter=0.5"], ["jitter", "0.5"]),
    "boundary not on the mesh": (lambda d: [write_case(d / "c.toml", POISEUILLE_TEXT + "\n[boundary.inlet]\nux = 1.0\n"),
                                            *SMALL], ["'inlet'", "not on the mesh"]),
    "unknown inner method": (lambda d: [POISEUILLE, *SMALL, "-petgran_inner_method", "foo"],
                             ["-petgran_inner_method", "foo", "apgd"]),
    "unknown inner method in the case": (lambda d: [POISEUILLE, *SMALL, "--set",
                                                    'solver.options="-petgran_inner_method foo"'],
                                         ["-petgran_inner_method", "foo"]),
    "negative tolerance": (lambda d: [POISEUILLE, *SMALL, "-petgran_tol", "-1"], ["-petgran_tol", "-1"]),
    "relaxation above 1": (lambda d: [POISEUILLE, *SMALL, "-petgran_relaxation", "2"], ["-petgran_relaxation", "2"]),
    "negative Anderson depth": (lambda d: [POISEUILLE, *SMALL, "-petgran_anderson_depth", "-1"],
                                ["-petgran_anderson_depth", "-1"]),
    "zero inner factor": (lambda d: [POISEUILLE, *SMALL, "-petgran_inner_factor", "0"], ["-petgran_inner_factor"]),
    "negative outer check": (lambda d: [POISEUILLE, *SMALL, "-petgran_inner_outer_check", "-1"],
                             ["-petgran_inner_outer_check", "-1"]),
    "unknown warm start": (lambda d: [POISEUILLE, *SMALL, "-petgran_warm_start", "guess"],
                           ["-petgran_warm_start", "guess", "secant"]),
    "FB residual with a yield stress": (lambda d: [POISEUILLE, *SMALL, "-petgran_residual", "fischer_burmeister"],
                                        ["Fischer-Burmeister", "alart_curnier"]),
    "unknown reference": (lambda d: [POISEUILLE, *SMALL, "--set", "reference.kind=couette"], ["couette"]),
    "--set without value": (lambda d: [POISEUILLE, "--set"], ["--set"]),
    "--set without =": (lambda d: [POISEUILLE, "--set", "rheology.bi"], ["table.key=value"]),
    "unknown long option": (lambda d: [POISEUILLE, "--fast"], ["--fast"]),
    "no case file": (lambda d: ["--set", "rheology.bi=0.3"], ["no case file"]),
}


@pytest.mark.parametrize("make_args, words", BAD_INPUTS.values(), ids=BAD_INPUTS.keys())
def test_bad_input_is_one_line_and_status_2(tmp_path, make_args, words):
    out = tmp_path / "out"
    result = petgran("run", *make_args(tmp_path), "--out", out, cwd=tmp_path)
    line = assert_failed_cleanly(result, out, 2)
    for word in words:
        assert word in line
    assert not (tmp_path / "out").exists()


def test_unknown_command_is_status_2(tmp_path):
    result = petgran("simulate", POISEUILLE, cwd=tmp_path)
    line = assert_failed_cleanly(result, tmp_path / "out", 2)
    assert "simulate" in line


@pytest.mark.parametrize("args", [(), ("--help",), ("run", "--help")])
def test_usage(tmp_path, args):
    result = petgran(*args, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "usage: petgran run CASE.toml" in result.stdout
    assert "exit status" in result.stdout


def test_mesh_that_is_not_a_table_is_an_input_error(tmp_path):
    case = write_case(tmp_path / "c.toml", "mesh = 1\n")
    assert_failed_cleanly(petgran("run", case, "--out", tmp_path / "out", cwd=tmp_path), tmp_path / "out", 2)


def test_boundary_that_is_not_a_table_is_an_input_error(tmp_path):
    case = write_case(tmp_path / "c.toml", 'boundary = 3\n[mesh]\nkind = "rectangle"\nh = 0.25\n')
    assert_failed_cleanly(petgran("run", case, "--out", tmp_path / "out", cwd=tmp_path), tmp_path / "out", 2)


def test_gravity_with_one_component_is_an_input_error(tmp_path):
    result = petgran("run", POISEUILLE, *SMALL, "--set", "forcing.gravity=[1.0]", "--out", tmp_path / "out",
                     cwd=tmp_path)
    assert_failed_cleanly(result, tmp_path / "out", 2)


def test_infinite_friction_is_an_input_error(tmp_path):
    result = petgran("run", POISEUILLE, *SMALL, "--set", "rheology.mu=inf", "--out", tmp_path / "out",
                     cwd=tmp_path)
    assert_failed_cleanly(result, tmp_path / "out", 2)


def test_petsc_failure_is_status_4_without_traceback(tmp_path):
    out = tmp_path / "out"
    result = petgran("run", POISEUILLE, *SMALL, "--out", out, "-petgran_A_pc_factor_mat_solver_type", "bogus",
                     cwd=tmp_path)
    assert result.returncode == 4
    assert "Traceback" not in result.stderr + result.stdout
    assert result.stderr.startswith("petgran: PETSc error")
    assert "bogus" in result.stderr
    assert_nothing_written(out)


def test_petsc_failure_ends_with_one_clear_line(tmp_path):
    result = petgran("run", POISEUILLE, *SMALL, "--out", tmp_path / "out",
                     "-petgran_A_pc_factor_mat_solver_type", "bogus", cwd=tmp_path)
    last = result.stderr.splitlines()[-1]
    assert last.startswith("petgran: PETSc error:") and "bogus" in last


def test_not_converged_is_status_3_and_writes_nothing(tmp_path):
    out = tmp_path / "out"
    result = petgran("run", POISEUILLE, *SMALL, "--out", out, "-petgran_max_it", "1", cwd=tmp_path)
    line = assert_failed_cleanly(result, out, 3, kind="not converged")
    assert "did not converge" in line
    assert "-petgran_max_it" in line          # says what to change


def test_diverged_velocity_solve_is_status_3(tmp_path):
    out = tmp_path / "out"
    result = petgran("run", POISEUILLE, *SMALL, "--out", out, "-petgran_A_ksp_type", "cg",
                     "-petgran_A_pc_type", "none", "-petgran_A_ksp_max_it", "1", cwd=tmp_path)
    line = assert_failed_cleanly(result, out, 3, kind="not converged")
    assert "petgran_A_" in line and "DIVERGED" in line


@pytest.fixture(scope="module")
def successful_run(tmp_path_factory):
    """The Poiseuille case at h = 1/8 through the console script."""
    cwd = tmp_path_factory.mktemp("run")
    out = cwd / "result"
    result = petgran("run", POISEUILLE, "--set", "mesh.h=0.125", "--set", "rheology.bi=0.4", "--out", out,
                     cwd=cwd, console_script=True)
    return result, out


def test_successful_run_exits_0_and_reports(successful_run):
    result, out = successful_run
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    assert "converged in" in result.stdout and str(out) in result.stdout
    assert sorted(p.name for p in out.iterdir()) == sorted(CONTRACT)


def test_fields_are_vertex_velocity_and_cell_stress(successful_run):
    _, out = successful_run
    fields = meshio.read(out / "fields.xdmf")
    n = (8 + 1) * (16 + 1)                     # vertices of the 8 x 16 grid
    assert fields.points.shape[0] == n
    assert fields.cells_dict["triangle"].shape == (2 * 8 * 16, 3)
    velocity, pressure = fields.point_data["velocity"], fields.cell_data["pressure"][0]
    assert velocity.shape == (n, 2)
    assert pressure.shape == (2 * 8 * 16,)
    assert fields.cell_data["stress"][0].reshape(-1, 9).shape == (2 * 8 * 16, 9)
    assert np.isfinite(velocity).all() and np.isfinite(pressure).all()
    # the velocity is the Poiseuille profile along x (Bi = 0.4, Re = 1)
    from petgran.fem.reference import poiseuille_velocity
    exact = poiseuille_velocity(fields.points[:, 1], 1.0, 0.4)
    assert np.abs(velocity[:, 0] - exact).max() < 0.02 * exact.max()
    assert np.abs(velocity[:, 1]).max() < 1e-4 * exact.max()      # solver tolerance
    # plane Poiseuille has no pressure (λ_N = 0), up to the discretisation
    assert np.abs(pressure).max() < 0.02


def test_summary_has_errors_solver_statistics_and_timings(successful_run):
    _, out = successful_run
    summary = json.loads((out / "summary.json").read_text())
    assert 0 < summary["errors"]["linf"] < 0.02
    assert 0 < summary["errors"]["h1"] < 0.05
    assert summary["solver"]["converged"] is True
    assert isinstance(summary["solver"]["fixed_point_iterations"], int)
    assert summary["solver"]["fixed_point_iterations"] >= 1
    assert summary["solver"]["alart_curnier_residual"] < 1e-6
    for phase in ("assembly", "setup", "solve"):
        assert summary["timings"][phase] >= 0
    assert summary["case"]["rheology"]["bi"] == 0.4
    assert summary["mesh"]["vertices"] == 9 * 17


def test_default_output_directory_is_out_slash_case_name(tmp_path):
    result = petgran("run", POISEUILLE, *SMALL, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert sorted(p.name for p in (tmp_path / "out" / "poiseuille").iterdir()) == sorted(CONTRACT)


def test_command_line_options_override_the_case_options(tmp_path):
    """solver.options from the case file, then the command line wins."""
    case = write_case(tmp_path / "c.toml", POISEUILLE_TEXT.replace(
        "[solver]", '[solver]\noptions = "-petgran_inner_method pg"'))
    from_case = petgran("run", case, *SMALL, "--out", tmp_path / "a", cwd=tmp_path)
    from_line = petgran("run", case, *SMALL, "--out", tmp_path / "b", "-petgran_inner_method", "spg", cwd=tmp_path)
    assert from_case.returncode == from_line.returncode == 0
    assert from_case.stderr == from_line.stderr == ""          # every option was read
    methods = [json.loads((tmp_path / d / "summary.json").read_text())["solver"]["inner_method"] for d in "ab"]
    assert methods == ["pg", "spg"]


def test_options_nothing_read_are_named_with_the_closest_name(tmp_path):
    case = write_case(tmp_path / "c.toml", POISEUILLE_TEXT.replace(
        "[solver]", '[solver]\noptions = "-petgran_inner_metod pg"'))
    result = petgran("run", case, *SMALL, "--out", tmp_path / "out", "-petgran_tl", "1e-3", "-petgran_monitor",
                     "-petgran_A_ksp_typ", "cg", "-options_left", "0", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    (line,) = result.stderr.splitlines()
    assert line.startswith("petgran: warning: not read by this run")
    assert "-petgran_tl (did you mean -petgran_tol?)" in line
    assert "-petgran_inner_metod (did you mean -petgran_inner_method?)" in line
    assert line.endswith("-petgran_A_ksp_typ")          # PETSc's own names: no petgran suggestion
    assert "monitor" not in line and "options_left" not in line


def test_help_lists_petgran_and_petsc_options(tmp_path):
    result = petgran("run", POISEUILLE, *SMALL, "--out", tmp_path / "out", "-help", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "-petgran_inner_method" in result.stdout
    assert "-petgran_tol" in result.stdout
    assert "-petgran_max_it" in result.stdout
    assert "-petgran_A_ksp_type" in result.stdout          # PETSc's own listing, with our prefix
    assert "-petgran_inner_tao_max_it" in result.stdout
    # each petgran option is listed once
    listed = [line for line in result.stdout.splitlines() if line.strip().startswith("-petgran_tol ")]
    assert len(listed) == 1


def test_inner_tao_view_shows_the_velocity_ksp(tmp_path):
    result = petgran("run", POISEUILLE, *SMALL, "--out", tmp_path / "out", "-petgran_inner_tao_view",
                     cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "Tao Object: (petgran_inner_)" in result.stdout
    assert "KSP Object: (petgran_A_)" in result.stdout
    assert "Delassus" in result.stdout


@pytest.mark.parametrize("words", [["--help"], ["options"]])
def test_a_reader_that_stops_early_ends_the_listing_quietly(tmp_path, words):
    """``petgran --help | head -1``: the pipe closes early; no traceback."""
    process = subprocess.Popen([sys.executable, "-m", "petgran.cli", *words], cwd=tmp_path, env=subprocess_env(),
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    process.stdout.readline()
    process.stdout.close()                      # as head does after its line
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 0 and stderr == "", stderr
