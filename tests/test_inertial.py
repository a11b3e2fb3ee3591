"""Inertial runs (§5): μ(I), the steady-state test, bad input, a kill and a
restart that reproduces the uninterrupted trajectory, serial against mpiexec."""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from petgran.errors import InputError
from petgran.problems.inertial import steady
from petgran.rheology.mu_of_i import MuOfI

from conftest import CASES, mpiexec_env, subprocess_env
from test_cli import petgran

DISCHARGE = CASES / "silo_discharge.toml"
# a coarse silo, 8 steps of 0.05 solved to FB < 1e-2, a checkpoint every step, a snapshot every other
SHORT = ["--set", "mesh.h_max=1.0", "--set", "mesh.outlet=2.0", "--set", "time.dt=0.05", "--set",
         "time.final_time=0.4", "--set", "time.checkpoint_every=1", "--set", "time.output_every=2",
         "--set", "solver.tol=1e-2"]


def test_mu_of_i_limits_and_values():
    law = MuOfI(mu_s=0.32, delta_mu=0.28, i0=0.4, grain=1 / 11.2)
    shear = np.array([0.0, 0.0, 1.0, 1.0, 1e6])
    pressure = np.array([0.0, 1.0, 0.0, 1 / 11.2 ** 2, 1.0])
    i = law.inertial_number(shear, pressure)
    assert i[0] == i[1] == 0 and np.isinf(i[2]) and i[3] == pytest.approx(1.0)
    mu = law.friction(i)
    assert np.isfinite(mu).all()
    assert mu[0] == mu[1] == 0.32 and mu[2] == pytest.approx(0.60)
    assert mu[3] == pytest.approx(0.32 + 0.28 / (0.4 / 1.0 + 1))                 # μ_s + Δμ/(I₀/I + 1)
    assert 0.32 < mu[4] < 0.60
    with pytest.raises(InputError):
        MuOfI(mu_s=0.32, delta_mu=-0.1, i0=0.4, grain=0.1)


def test_steady_compares_the_means_of_two_windows():
    times = list(np.arange(1, 201) * 0.05)
    fluctuating = [1.0 + 0.05 * np.sin(t * 2 * np.pi * 3.3) for t in times]   # about ±5 %, mean steady
    assert steady(times, fluctuating, 2.0, 2e-2)
    growing = [t for t in times]
    assert not steady(times, growing, 2.0, 2e-2)
    assert not steady(times[:30], fluctuating[:30], 2.0, 1.0)                 # shorter than two windows


@pytest.mark.parametrize("override, words", [
    ("time.dt=0", "time.dt must be positive"),
    ("time.dt=-0.1", "time.dt must be positive"),
    ("time.final_time=0.001", "time.final_time must be at least one step"),
    ("mu_i.mu_s=0.3", "mu_i.delta_mu is missing"),
    ("time.output_every=0", "time.output_every must be a positive integer"),
])
def test_bad_time_input_is_one_line_and_status_2(tmp_path, override, words):
    result = petgran("run", DISCHARGE, "--set", override, "--out", tmp_path / "out", cwd=tmp_path)
    assert result.returncode == 2
    (line,) = result.stderr.splitlines()
    assert words in line, line
    assert not (tmp_path / "out").exists()


def test_mu_of_i_out_of_range_is_an_input_error(tmp_path):
    sets = ["--set", "mu_i.mu_s=0.32", "--set", "mu_i.delta_mu=0.28", "--set", "mu_i.i0=-0.4", "--set",
            "mu_i.grain=0.09"]
    result = petgran("run", DISCHARGE, *sets, "--out", tmp_path / "out", cwd=tmp_path)
    assert result.returncode == 2 and "i0 > 0" in result.stderr


def _history(out):
    summary = json.loads((out / "summary.json").read_text())
    return summary, np.array(summary["steps"]["discharge"])


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    cwd = tmp_path_factory.mktemp("whole")
    result = petgran("run", DISCHARGE, *SHORT, "--out", cwd / "out", cwd=cwd)
    assert result.returncode == 0, result.stderr
    return cwd / "out"


def test_a_run_writes_its_series_and_step_table(uninterrupted):
    import meshio
    summary, rates = _history(uninterrupted)
    assert summary["time"]["ended"] == "final time" and summary["time"]["steps"] == 8
    assert len(rates) == 8 and rates[-1] > rates[0] > 0                  # the silo starts to discharge
    assert set(summary["steps"]) >= {"step", "time", "discharge", "delassus_products", "seconds"}
    reader = meshio.xdmf.TimeSeriesReader(str(uninterrupted / "series.xdmf"))
    points, cells = reader.read_points_cells()
    times = [reader.read_data(k)[0] for k in range(reader.num_steps)]
    assert times == pytest.approx([0.1, 0.2, 0.3, 0.4])
    assert not [p for p in uninterrupted.parent.iterdir() if p.name.endswith(".petgran-work")]


def test_a_purely_plastic_run_has_no_viscosity_to_slow_it(tmp_path, uninterrupted):
    """1/Re = 0 (Remark 2): A is the mass term alone, the law's metric |e|/Δt.
    Without the viscous stress the silo discharges faster than at Re = 100,
    by little (2/Re = 0.02): measured 3.2 % at t = 0.4."""
    result = petgran("run", DISCHARGE, *SHORT, "--set", "rheology.re=inf", "--out", tmp_path / "out", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    summary, rates = _history(tmp_path / "out")
    _, viscous = _history(uninterrupted)
    assert summary["case"]["rheology"]["re"] == "inf"          # strict JSON
    assert np.isfinite(rates).all() and rates[-1] > rates[0] > 0
    assert viscous[-1] < rates[-1] < 1.1 * viscous[-1]


def test_a_killed_run_restarts_on_the_uninterrupted_trajectory(tmp_path, uninterrupted):
    out = tmp_path / "out"
    process = subprocess.Popen([sys.executable, "-m", "petgran.cli", "run", str(DISCHARGE), *SHORT, "--out",
                                str(out)], cwd=tmp_path, env=subprocess_env(), stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    checkpoint = tmp_path / ".out.petgran-work" / "checkpoint.json"
    deadline = time.time() + 120
    while time.time() < deadline:                     # kill it once a few steps are checkpointed
        line = process.stdout.readline()
        if line.startswith("step     4"):
            break
    process.send_signal(signal.SIGKILL)
    process.communicate()
    assert checkpoint.exists() and not out.exists()
    resumed = petgran("run", DISCHARGE, *SHORT, "--out", out, "--restart", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    _, rates = _history(out)
    _, whole = _history(uninterrupted)
    np.testing.assert_array_equal(rates, whole)      # bit for bit: the state is the whole checkpoint


def test_a_restart_from_another_case_is_refused(tmp_path):
    out = tmp_path / "out"
    work = tmp_path / ".out.petgran-work"
    code = [sys.executable, "-m", "petgran.cli", "run", str(DISCHARGE), *SHORT, "--out", str(out)]
    process = subprocess.Popen(code, cwd=tmp_path, env=subprocess_env(), stdout=subprocess.PIPE, text=True)
    while not process.stdout.readline().startswith("step     2"):
        pass
    process.kill()
    process.communicate()
    before = sorted(os.listdir(work))
    other = petgran("run", DISCHARGE, *SHORT, "--set", "rheology.mu=0.4", "--out", out, "--restart", cwd=tmp_path)
    assert other.returncode == 2 and "from another case" in other.stderr
    assert sorted(os.listdir(work)) == before and not out.exists()


@pytest.mark.parametrize("ranks", [2])
def test_two_ranks_give_the_serial_discharge(tmp_path, uninterrupted, ranks):
    result = subprocess.run(["mpiexec", "-n", str(ranks), "--oversubscribe", sys.executable, "-m", "petgran.cli",
                             "run", str(DISCHARGE), *SHORT, "--out", str(tmp_path / "out"), "--quiet"],
                            cwd=tmp_path, env=mpiexec_env(), capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    _, parallel = _history(tmp_path / "out")
    _, serial = _history(uninterrupted)
    # each step is solved to FB < 1e-2; measured 1.5e-9 relative over the 8 steps (the folded ADMM
    # took the same path on both), but two runs may stop a step at different iterates: the bound
    # is the solver's (8e-5 relative where they did, at FB < 3e-3; 7e-3 for APGD's Cadoux loop)
    assert np.abs(parallel - serial).max() <= 5e-3 * np.abs(serial).max()
    # the ranks wrote the serial run's series: the same mesh, times and fields (2e-7 apart measured)
    import meshio
    series = [meshio.xdmf.TimeSeriesReader(str(out / "series.xdmf")) for out in (tmp_path / "out", uninterrupted)]
    (points, cells), (serial_points, serial_cells) = (reader.read_points_cells() for reader in series)
    np.testing.assert_array_equal(points, serial_points)
    np.testing.assert_array_equal(cells[0].data, serial_cells[0].data)
    assert series[0].num_steps == series[1].num_steps == 4
    for k in range(4):
        (t, fields, _), (serial_t, serial_fields, _) = (reader.read_data(k) for reader in series)
        assert t == serial_t
        velocity, serial_velocity = fields["velocity"], serial_fields["velocity"]
        assert np.abs(velocity - serial_velocity).max() <= 5e-3 * np.abs(serial_velocity).max()


def test_a_killed_two_rank_run_restarts_from_its_ranks_checkpoint(tmp_path, uninterrupted):
    """Each rank writes its part, rank 0 points checkpoint.json at them: a
    restart on two ranks continues the run (the serial rates to the solver's bound)."""
    out = tmp_path / "out"
    code = ["mpiexec", "-n", "2", "--oversubscribe", sys.executable, "-m", "petgran.cli", "run", str(DISCHARGE),
            *SHORT, "--out", str(out)]
    process = subprocess.Popen(code, cwd=tmp_path, env=mpiexec_env(), stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and not process.stdout.readline().startswith("step     4"):
        pass
    os.killpg(process.pid, signal.SIGKILL)
    process.communicate()
    work = tmp_path / ".out.petgran-work"
    pointer = json.loads((work / "checkpoint.json").read_text())
    assert pointer["ranks"] == 2 and pointer["step"] >= 3 and not out.exists()   # step 4 printed, then written
    assert all((work / f"checkpoint.{pointer['step']:08d}.r{rank}.npz").exists() for rank in (0, 1))
    resumed = subprocess.run([*code, "--restart", "--quiet"], cwd=tmp_path, env=mpiexec_env(), capture_output=True,
                             text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    _, rates = _history(out)
    _, serial = _history(uninterrupted)
    assert len(rates) == 8 and np.abs(rates - serial).max() <= 5e-3 * np.abs(serial).max()


def test_a_restart_on_another_number_of_ranks_is_refused(tmp_path):
    out = tmp_path / "out"
    code = [sys.executable, "-m", "petgran.cli", "run", str(DISCHARGE), *SHORT, "--out", str(out)]
    process = subprocess.Popen(code, cwd=tmp_path, env=subprocess_env(), stdout=subprocess.PIPE, text=True)
    while not process.stdout.readline().startswith("step     2"):
        pass
    process.kill()
    process.communicate()
    result = subprocess.run(["mpiexec", "-n", "2", "--oversubscribe", *code, "--restart"], cwd=tmp_path,
                            env=mpiexec_env(), capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert "written by 1 rank(s), this run has 2: restart it on as many" in result.stderr
    assert not out.exists()
