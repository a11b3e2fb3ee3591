"""Every command the README shows for running cases works as written, with
the defaults (the ``sh`` blocks' lines that start with ``.venv/bin/petgran``,
``mpiexec`` or ``make case-``).  The silo batch (``make case-silo``) is
run by tests/test_bench.py in its quick mode, the benchmarks not at all."""
import pathlib
import re
import shlex
import subprocess

import pytest

from conftest import mpiexec_env

ROOT = pathlib.Path(__file__).resolve().parents[1]
RUNNABLE = (".venv/bin/petgran", "mpiexec", "make case-")


def readme_commands():
    text = (ROOT / "README.md").read_text()
    commands = []
    for block in re.findall(r"```sh\n(.*?)```", text, flags=re.S):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split("  #")[0].strip()
            if line.startswith(RUNNABLE) and not line.startswith("make case-silo"):
                commands.append(line)
    return commands


def test_the_readme_shows_runnable_commands():
    commands = readme_commands()
    assert any(c.startswith("mpiexec") for c in commands) and any(c.startswith("make case-") for c in commands)
    assert "make case-silo SILO=--quick" in (ROOT / "README.md").read_text()      # tests/test_bench.py runs it


@pytest.mark.parametrize("command", readme_commands())
def test_readme_command_runs(command):
    result = subprocess.run(shlex.split(command), cwd=ROOT, env=mpiexec_env(), capture_output=True, text=True,
                            timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "warning" not in result.stderr
