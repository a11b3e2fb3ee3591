"""The output a user trusts: the written stress obeys the law it was solved
under, --out is checked before any work, a result set appears whole or not
at all, a failure never leaves an older converged result, an interrupt ends
cleanly (serial and under mpiexec)."""
import json
import os
import signal
import subprocess
import sys
import time

import meshio
import numpy as np
import pytest

from conftest import POISEUILLE, SILO, mpiexec_env, subprocess_env
from test_cli import CONTRACT, petgran

SMALL = ["--set", "mesh.h=0.25"]


@pytest.fixture(scope="module")
def silo_run(tmp_path_factory):
    """The shipped silo case with its own defaults."""
    cwd = tmp_path_factory.mktemp("silo")
    result = petgran("run", SILO, "--out", cwd / "out", cwd=cwd)
    return result, cwd / "out"


def yield_excess(stress, pressure, mu, bi):
    """|τ| − (μp + Bi) from the written Cartesian tensors λ = pI − τ (2D, padded to 3x3)."""
    lam = stress.reshape(-1, 3, 3)[:, :2, :2]
    p = np.trace(lam, axis1=1, axis2=2) / 2
    tau = p[:, None, None] * np.eye(2) - lam
    norm = np.sqrt(np.einsum("nij,nij->n", tau, tau) / 2)          # |τ| = √(τ:τ/2)
    assert np.allclose(p, pressure)
    return norm - (mu * p + bi)


def test_the_shipped_silo_converges_with_its_own_defaults(silo_run):
    result, out = silo_run
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["solver"]["stopping_test"] == {"residual": "fischer_burmeister", "tol": 1e-2, "max_it": 200,
                                                  "stagnation": 30}
    assert summary["solver"]["stopping_residual"] < 1e-2


def test_the_written_stress_satisfies_the_yield_condition(silo_run):
    """Per cell (the weighted mean of its constraint points, inside the convex
    cone): |τ| ≤ μp + Bi and p ≥ 0 to the solver's tolerance, on every cell."""
    _, out = silo_run
    fields = meshio.read(out / "fields.xdmf")
    stress, pressure = fields.cell_data["stress"][0], fields.cell_data["pressure"][0]
    assert stress.shape[1:] in ((3, 3), (9,))
    assert len(pressure) == len(fields.cells_dict["triangle"])
    tol = 1e-2                                  # the FB tolerance, stress units
    assert yield_excess(stress, pressure, 0.5, 0.0).max() <= tol
    assert pressure.min() >= -tol
    assert pressure.max() > 1.0                 # a real stress field (ρgH = 8 at the floor)


def test_two_ranks_write_the_serial_fields_together(silo_run, tmp_path):
    """Under mpiexec -n 2 each rank writes its block of fields.h5: the file
    holds the serial run's mesh, in its order, and its fields."""
    command = ["mpiexec", "-n", "2", "--oversubscribe", sys.executable, "-m", "petgran.cli", "run", str(SILO),
               "--out", str(tmp_path / "out")]
    done = subprocess.run(command, cwd=tmp_path, env=mpiexec_env(), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    serial, parallel = (meshio.read(d / "fields.xdmf") for d in (silo_run[1], tmp_path / "out"))
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["solver"]["ranks"] == 2
    np.testing.assert_array_equal(parallel.points, serial.points)
    np.testing.assert_array_equal(parallel.cells[0].data, serial.cells[0].data)
    velocity = serial.point_data["velocity"]
    assert np.abs(parallel.point_data["velocity"] - velocity).max() < 1e-6 * np.abs(velocity).max()
    for name in ("stress", "pressure"):
        assert np.abs(parallel.cell_data[name][0] - serial.cell_data[name][0]).max() < 1e-6


def test_history_columns_are_labelled(silo_run):
    _, out = silo_run
    history = json.loads((out / "summary.json").read_text())["solver"]["history"]
    assert set(history) == {"iteration", "seconds", "residual"}
    assert len(history["iteration"]) == len(history["residual"]) >= 2


@pytest.mark.parametrize("target", ["/proc/petgran-out", "file/under"])
def test_unwritable_out_is_refused_before_any_work(tmp_path, target):
    (tmp_path / "file").write_text("a file")
    start = time.perf_counter()
    result = petgran("run", SILO, "--set", "mesh.vertices=41509", "--out", target, cwd=tmp_path)
    assert result.returncode == 2
    (line,) = result.stderr.splitlines()
    assert line.startswith("petgran: error: --out") and "Traceback" not in result.stderr
    assert time.perf_counter() - start < 20          # Mesh 4's solve never started


def test_foreign_files_in_out_are_refused(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    result = petgran("run", POISEUILLE, *SMALL, "--out", out, cwd=tmp_path)
    assert result.returncode == 2 and "did not write" in result.stderr
    assert (out / "notes.txt").read_text() == "mine"


def test_a_failed_run_replaces_an_older_converged_result(tmp_path):
    out = tmp_path / "out"
    assert petgran("run", POISEUILLE, *SMALL, "--out", out, cwd=tmp_path).returncode == 0
    result = petgran("run", POISEUILLE, *SMALL, "--out", out, "-petgran_max_it", "1", cwd=tmp_path)
    assert result.returncode == 3
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["solver"]["converged"] is False and "did not converge" in summary["solver"]["error"]
    # and a later success replaces the failure as a whole
    assert petgran("run", POISEUILLE, *SMALL, "--out", out, cwd=tmp_path).returncode == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(CONTRACT)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".petgran-")]


def test_stale_staging_of_a_dead_process_is_removed(tmp_path):
    import socket
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True).stdout.strip()
    stale = tmp_path / f".petgran-staging-{socket.gethostname()}-{dead}-abc"
    stale.mkdir()
    (stale / "fields.h5").write_text("partial")
    assert petgran("run", POISEUILLE, *SMALL, "--out", tmp_path / "out", cwd=tmp_path).returncode == 0
    assert not stale.exists()


def _interrupt(command, tmp_path, delay):
    """SIGINT ``delay`` seconds after the solve began (its first monitor line),
    to the process group as a terminal's Ctrl-C sends it (under mpiexec: to the
    ranks too, not only to mpiexec, which would kill them at its own pace)."""
    process = subprocess.Popen([*command, "-petgran_monitor"], cwd=tmp_path, env=mpiexec_env(),
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    first = process.stdout.readline()
    assert "petgran fixed point" in first, first
    time.sleep(delay)
    os.killpg(process.pid, signal.SIGINT)
    stdout, stderr = process.communicate(timeout=60)
    return process.returncode, stdout, stderr


def test_ctrl_c_ends_cleanly(tmp_path):
    """SIGINT during the solve of silo Mesh 4: exit 130, one line, no
    traceback, no PETSc SEGV, nothing written."""
    out = tmp_path / "out"
    status, stdout, stderr = _interrupt([sys.executable, "-m", "petgran.cli", "run", str(SILO), "--set",
                                         "mesh.vertices=41509", "--out", str(out)], tmp_path, 1.0)
    assert status == 130, stderr
    assert stderr.splitlines() == ["petgran: interrupted: SIGINT; nothing written"]
    assert "SEGV" not in stdout + stderr and "Traceback" not in stdout + stderr
    assert not out.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".petgran-")]


def test_ctrl_c_under_mpiexec_is_one_line(tmp_path):
    mpiexec = ["mpiexec", "-n", "2", "--oversubscribe", sys.executable, "-m", "petgran.cli"]
    status, stdout, stderr = _interrupt([*mpiexec, "run", str(SILO), "--set", "mesh.vertices=41509", "--out",
                                         str(tmp_path / "out")], tmp_path, 1.0)
    assert status != 0
    lines = [line for line in stderr.splitlines() if line.startswith("petgran:")]
    assert len(lines) == 1 and lines[0].startswith("petgran: interrupted:"), stderr
    assert "SEGV" not in stdout + stderr and "Traceback" not in stdout + stderr
    assert not (tmp_path / "out").exists()


def test_options_and_help_need_no_case(tmp_path):
    listed = petgran("options", cwd=tmp_path)
    assert listed.returncode == 0 and listed.stderr == ""
    lines = listed.stdout.splitlines()
    assert any(line.startswith("-petgran_tol <") for line in lines)
    assert any(line.startswith("-petgran_inner_admm_penalty <0.3>") for line in lines)
    assert len({line.split()[0] for line in lines if line.startswith("-")}) == sum(
        line.startswith("-") for line in lines)                     # each once
    usage = petgran("--help", cwd=tmp_path)
    assert usage.returncode == 0 and "petgran options" in usage.stdout


def test_errors_under_mpiexec_are_printed_once(tmp_path):
    command = ["mpiexec", "-n", "2", "--oversubscribe", sys.executable, "-m", "petgran.cli", "run",
               str(POISEUILLE), "--set", "mesh.h=abc"]
    result = subprocess.run(command, cwd=tmp_path, env=mpiexec_env(), capture_output=True, text=True,
                            timeout=120)
    lines = [line for line in result.stderr.splitlines() if line.startswith("petgran:")]
    assert lines == ["petgran: error: mesh.h must be a finite number, got 'abc'"], result.stderr


def test_a_kill_during_the_write_leaves_no_result(tmp_path, monkeypatch):
    """The result set is swapped in by renames: a process killed while the
    fields are written leaves DIR as it was (here: absent) and its staging is
    removed by the next run."""
    code = (f"import os, sys; sys.argv = ['petgran', 'run', {str(POISEUILLE)!r}, '--set', 'mesh.h=0.25', "
            f"'--out', 'out'];"
            "import petgran.io.output as o; real = o._write_summary\n"
            "def dying(*a): real(*a); os.kill(os.getpid(), 9)\n"
            "o._write_summary = dying\n"
            "from petgran.cli import main; main()")
    killed = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=subprocess_env(),
                            capture_output=True, text=True, timeout=120)
    assert killed.returncode == -9
    assert not (tmp_path / "out").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".petgran-staging-")]
    assert petgran("run", POISEUILLE, *SMALL, "--out", tmp_path / "out", cwd=tmp_path).returncode == 0
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".petgran-")]
    assert os.listdir(tmp_path / "out")
