"""The Table 2 benchmark script on Mesh 1 (a few seconds): its outputs exist
and hold what they claim, with and without a reference run."""
import json
import os
import subprocess
import sys

import pytest

from conftest import ROOT


def table2(out, *args):
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PETSC_OPTIONS", "OMPI_COMM_WORLD", "PMI_"))}
    return subprocess.run([sys.executable, "scripts/table2.py", "--out", str(out), "--meshes", "1",
                           "--solvers", "apgd (default)", "--ranks", "0", "--sweep", *args],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("reference", ["projected_gradient", "none"])
def test_table2_writes_rows_figures_and_errors(tmp_path, reference):
    done = table2(tmp_path, "--ref-solver", reference, "--ref-tol", "1e-3")
    assert done.returncode == 0, done.stderr
    for name in ("table2.md", "table2.json", "fig15.png", "work_precision.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    (row,) = json.loads((tmp_path / "table2.json").read_text())["rows"]
    assert row["status"] == "ok" and row["solver"] == "apgd (default)"
    assert row["fb_residual"] < row["tol"] == 1e-2
    assert row["linear_solve_seconds"] > 0 and row["delassus_products"] > 0
    if reference == "none":
        assert row["velocity_error"] is None and row["reference"] == "none"
    else:
        # FB < 1e-2 against FB < 1e-3: the error is of the order of the tolerance, not zero
        assert 1e-4 < row["velocity_error"] < 5e-2
    line = next(l for l in (tmp_path / "table2.md").read_text().splitlines() if l.startswith("| 1 |"))
    assert len(line.strip("|").split("|")) == 18
