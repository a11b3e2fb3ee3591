"""Every case shipped in cases/ converges with its own settings, serial and
under mpiexec -n 2, and says so in its summary (a time-dependent case over
its first five steps: its whole run is a batch, ``make case-silo``)."""
import json
import subprocess
import sys
import tomllib

import pytest

from conftest import CASES, mpiexec_env

SHIPPED = sorted(CASES.glob("*.toml"))
DT = {case.stem: tomllib.loads(case.read_text())["time"]["dt"] for case in SHIPPED
      if "time" in tomllib.loads(case.read_text())}


@pytest.mark.parametrize("ranks", [1, 2])
@pytest.mark.parametrize("case", SHIPPED, ids=[c.stem for c in SHIPPED])
def test_shipped_case_converges_with_its_defaults(tmp_path, case, ranks):
    launcher = ["mpiexec", "-n", "2", "--oversubscribe"] if ranks == 2 else []
    steps = ["--quiet", "--set", f"time.final_time={5 * DT[case.stem]}"] if case.stem in DT else []
    result = subprocess.run([*launcher, sys.executable, "-m", "petgran.cli", "run", str(case), "--out",
                             str(tmp_path / "out"), *steps], cwd=tmp_path, env=mpiexec_env(), capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stderr == ""
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    stats = summary["solver"]
    assert stats["converged"] and stats["ranks"] == ranks
    if case.stem in DT:
        assert summary["time"]["steps"] == 5 and max(summary["steps"]["residual"]) < stats["stopping_test"]["tol"]
    else:
        assert stats["stopping_residual"] < stats["stopping_test"]["tol"]
