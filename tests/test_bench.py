"""The Table 2 benchmark script on Mesh 1 (a few seconds): its outputs exist
and hold what they claim, with and without a reference run."""
import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, subprocess_env


def table2(out, *args):
    env = subprocess_env()
    return subprocess.run([sys.executable, "scripts/table2.py", "--out", str(out), "--meshes", "1",
                           "--solvers", "default (folded admm)", "--ranks", "0", "--sweep", *args],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("reference", ["projected_gradient", "none"])
def test_table2_writes_rows_figures_and_errors(tmp_path, reference):
    done = table2(tmp_path, "--ref-solver", reference, "--ref-tol", "1e-3")
    assert done.returncode == 0, done.stderr
    for name in ("table2.md", "table2.json", "fig15.png", "work_precision.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    (row,) = json.loads((tmp_path / "table2.json").read_text())["rows"]
    assert row["status"] == "ok" and row["solver"] == "default (folded admm)"
    assert row["fb_residual"] < row["tol"] == 1e-2
    assert row["linear_solve_seconds"] > 0 and row["delassus_products"] > 0
    # the set-up + solve column leaves the assembly out of the whole run's seconds
    assert 0 < row["solve_ratio_to_linear_solve"] < row["ratio_to_linear_solve"]
    if reference == "none":
        assert row["velocity_error"] is None and row["reference"] == "none"
    else:
        # FB < 1e-2 against FB < 1e-3: the error is of the order of the tolerance, not zero
        assert 1e-4 < row["velocity_error"] < 5e-2
    line = next(l for l in (tmp_path / "table2.md").read_text().splitlines() if l.startswith("| 1 |"))
    assert len(line.strip("|").split("|")) == 19


def test_a_stopped_loop_keeps_its_history_for_fig15(tmp_path):
    env = subprocess_env()
    done = subprocess.run([sys.executable, "scripts/table2.py", "--out", str(tmp_path), "--meshes", "1",
                           "--solvers", "primal-dual, Coulomb form", "--ranks", "0", "--sweep", "--ref-solver",
                           "none", "--tol", "1e-8", "--max-it", "3"],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    (row,) = json.loads((tmp_path / "table2.json").read_text())["rows"]
    assert row["status"].startswith("not converged") and "after 3 iterations" in row["status"]
    assert row["history"]["iteration"] == [0, 1, 2, 3] and min(row["history"]["residual"]) > 1e-8
    assert (tmp_path / "fig15.png").stat().st_size > 0


def test_table2_reference_cache_is_written_then_read(tmp_path):
    cache = tmp_path / "refs"
    args = ("--ref-solver", "projected_gradient", "--ref-tol", "1e-3", "--ref-cache", str(cache))
    first = table2(tmp_path / "a", *args)
    assert first.returncode == 0, first.stderr
    (stored,) = cache.iterdir()
    assert stored.name == "reference-mesh1-projected_gradient-0.001.npz"
    second = table2(tmp_path / "b", *args)
    assert second.returncode == 0, second.stderr
    assert f"reference read from {stored}" in second.stdout
    errors = [json.loads((tmp_path / d / "table2.json").read_text())["rows"][0]["velocity_error"] for d in "ab"]
    assert errors[0] == errors[1] and errors[0] > 0
    np.savez(stored, velocity=np.zeros(3), seconds=1.0, fb_residual=0.0)     # another mesh's file
    third = table2(tmp_path / "c", *args)
    assert third.returncode != 0 and "delete it to recompute" in third.stderr


def robustness(out, *args):
    env = subprocess_env()
    return subprocess.run([sys.executable, "scripts/robustness.py", "--out", str(out), "--families", "mesh1",
                           "--factors", "0.3", *args], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=300)


def test_robustness_applies_its_options_and_records_them(tmp_path):
    """The family benchmark on the three Mesh 1-size meshes (seconds), with
    and without -petgran_inner_fold 0: the option reaches every run."""
    default, cadoux = tmp_path / "default", tmp_path / "cadoux"
    assert robustness(default).returncode == 0
    done = robustness(cadoux, "--options=-petgran_inner_fold 0")
    assert done.returncode == 0, done.stderr
    runs = [json.loads((d / "robustness.json").read_text()) for d in (default, cadoux)]
    assert runs[0]["options"] == {} and runs[1]["options"] == {"petgran_inner_fold": "0"}
    assert "options `-petgran_inner_fold 0`" in (cadoux / "robustness.md").read_text()
    for run in runs:
        assert [r["status"] for r in run["rows"]] == ["ok"] * 3
    # the Cadoux loop alone needs more products than the folded ADMM on every mesh
    for folded, plain in zip(*(run["rows"] for run in runs)):
        assert plain["products"] > folded["products"]
    bad = robustness(tmp_path / "bad", "--options=3 -petgran_tol")
    assert bad.returncode != 0 and "without an option name" in bad.stderr


def linear_solvers(out, *args):
    return subprocess.run([sys.executable, "scripts/linear_solvers.py", "--out", str(out), "--meshes", "1",
                           "--three-d-h", "--ranks", "1", *args], cwd=ROOT, env=subprocess_env(), capture_output=True,
                          text=True, timeout=300)


def test_linear_solvers_compare_the_velocity_solvers_on_one_solve(tmp_path):
    """The linear-solver benchmark on Mesh 1: every serial solver reaches the
    same solution in the same products, CG counts its iterations; a run past
    --timeout is a row with its reason."""
    done = linear_solvers(tmp_path)
    assert done.returncode == 0, done.stderr
    rows = {r["solver"]: r for r in json.loads((tmp_path / "linear_solvers.json").read_text())["rows"]}
    assert [r["status"] for r in rows.values()] == ["ok"] * 4
    cholmod = rows["CHOLMOD (default)"]
    for row in rows.values():
        assert row["products"] == cholmod["products"] and row["fb_residual"] < 1e-2
    # a factorisation is one application per solve; CG needs several
    assert cholmod["ksp_iterations"] == cholmod["products"] + 2
    for name in ("CG + BoomerAMG, warm start", "CG + GAMG, warm start"):
        assert rows[name]["ksp_iterations"] > 2 * cholmod["ksp_iterations"]
    table = (tmp_path / "linear_solvers.md").read_text()
    assert "| 1 | 658 | 5054 | 1 | CG + GAMG, warm start |" in table
    late = linear_solvers(tmp_path / "late", "--timeout", "0.01")
    assert late.returncode == 0, late.stderr
    rows = json.loads((tmp_path / "late" / "linear_solvers.json").read_text())["rows"]
    assert [r["status"] for r in rows] == ["over 0.01 s"] * 4
    assert "| 1 |  |  | 1 | CHOLMOD (default) | over 0.01 s |" in (tmp_path / "late" / "linear_solvers.md").read_text()


def test_silo_sweep_quick_fits_and_resumes(tmp_path):
    """make case-silo SILO=--quick: three coarse, short runs, the fits, the
    table and the plot; a rerun skips the finished runs."""
    command = [sys.executable, "scripts/silo_sweep.py", "--out", str(tmp_path), "--quick"]     # make case-silo SILO=--quick
    first = subprocess.run(command, cwd=ROOT, env=subprocess_env(), capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr
    result = json.loads((tmp_path / "silo_sweep.json").read_text())
    rates = [row["discharge"] for row in result["rows"]]
    assert rates == sorted(rates) and rates[0] > 0                 # a wider outlet discharges more
    assert np.isfinite(result["fit"]["C"]) and result["fit"]["C"] > 0
    for name in ("silo_sweep.md", "fig9.png"):
        assert (tmp_path / name).stat().st_size > 0
    assert "| paper | 1.35 | 0.83 |" in (tmp_path / "silo_sweep.md").read_text()
    again = subprocess.run(command, cwd=ROOT, env=subprocess_env(), capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and "D = " not in again.stdout       # every run skipped


def test_silo_fits_recover_a_known_law_and_a_contrast(tmp_path):
    """The Beverloo fits of scripts/silo_sweep.py on exact data: C, k and the
    exponent come back; a linear law (Newtonian-like) is told from 3/2 by the
    free exponent, and scripts/silo_contrast.py tabulates both."""
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import silo_sweep
    finally:
        sys.path.pop(0)
    outlets = np.array([0.5, 0.75, 1.0, 1.25, 1.5, 2.0])
    beverloo = 1.35 * (outlets - 0.83 * silo_sweep.GRAIN) ** 1.5
    c, k = silo_sweep.beverloo_fit(outlets, beverloo)
    assert c == pytest.approx(1.35, rel=1e-9) and k == pytest.approx(0.83, rel=1e-9)
    c_n, k_n, n = silo_sweep.free_exponent_fit(outlets, beverloo, (c, k))
    assert n == pytest.approx(1.5, abs=1e-6) and silo_sweep.misfit(outlets, beverloo, c, k) < 1e-12
    linear = 1.7 * outlets
    c_l, k_l, n_l = silo_sweep.free_exponent_fit(outlets, linear, silo_sweep.beverloo_fit(outlets, linear))
    assert n_l == pytest.approx(1.0, abs=1e-4)
    assert silo_sweep.misfit(outlets, linear, *silo_sweep.beverloo_fit(outlets, linear)) > 1e-2
    for name, rates, words, fits in (("granular", beverloo, ["--mu", "0.5"], (c, k, n)),
                                     ("newtonian", linear, ["--mu", "0"], (c_l, k_l, n_l))):
        (tmp_path / name).mkdir()
        sweep = {"command": ["silo_sweep.py", *words], "rows": [{"outlet": d, "discharge": q}
                                                                  for d, q in zip(outlets, rates)],
                 "fit": {"C": fits[0], "k": fits[1], "misfit": 0.0},
                 "free_fit": {"C": fits[0], "k": fits[1], "exponent": fits[2], "misfit": 0.0}}
        (tmp_path / name / "silo_sweep.json").write_text(json.dumps(sweep))
    result = subprocess.run([sys.executable, "scripts/silo_contrast.py", "--out", str(tmp_path / "contrast"),
                             str(tmp_path / "granular"), str(tmp_path / "newtonian")],
                            cwd=ROOT, env=subprocess_env(), capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    table = (tmp_path / "contrast" / "contrast.md").read_text()
    assert "| granular (mu 0.5, Bi 0, Re 100) |" in table and "| Newtonian (mu 0, Bi 0, Re 100) |" in table
    assert (tmp_path / "contrast" / "contrast.png").stat().st_size > 0


def test_the_mu_limit_fit_recovers_a_power_of_h_and_refuses_a_broken_bracket():
    """scripts/primal_dual.py's fit over bracket midpoints, h ∝ vertices^-1/2:
    midpoints on μ = 0.6 h^0.4 give p = 0.4 back; a bracket whose upper μ
    converged is named instead of fitted."""
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        import primal_dual
    finally:
        sys.path.pop(0)
    vertices = [670, 2703, 10403, 41509]
    rows = []
    for v in vertices:
        mid = 0.6 * (vertices[0] / v) ** 0.2
        for mu, status in ((mid - 0.005, 0), (mid + 0.005, 3)):
            rows.append({"name": f"{v} {mu:.4f}", "status": status,
                         "sets": [f"mesh.vertices={v}", f"rheology.mu={mu!r}"]})
    assert "μ_limit ∝ h^0.40;" in primal_dual.fitted_limit(rows)
    rows[3]["status"] = 0
    assert primal_dual.fitted_limit(rows).startswith(f"No fit: {rows[2]['name']} / {rows[3]['name']}")
