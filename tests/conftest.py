"""Shared fixtures: the PETSc options database kept clean, the case files,
output directories, and small Poiseuille cases built with overrides.

The PETSc options database is global per process.  Tests that set options
use the ``petsc_options`` fixture; on top of that every test runs inside
``_isolated_petsc_options``, which restores the database to what it was
before the test, so that one test's options never become the next
test's.
"""
import os
import pathlib

import pytest

import petgran  # noqa: F401  (before PETSc loads BLAS: one BLAS thread, see petgran/__init__.py)
from petgran import options

ROOT = pathlib.Path(__file__).resolve().parent.parent
CASES = ROOT / "cases"
POISEUILLE = CASES / "poiseuille.toml"
SILO = CASES / "silo_creeping.toml"


def subprocess_env():
    """This process's environment without what would leak into a child run:
    PETSC_OPTIONS and the MPI launcher's variables (under mpiexec)."""
    return {k: v for k, v in os.environ.items() if not k.startswith(("PETSC_OPTIONS", "OMPI_COMM_WORLD", "PMI_", "PMIX_"))}


def mpiexec_env():
    """subprocess_env() for a child mpiexec (OpenMPI refuses root without these)."""
    return {**subprocess_env(), "OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1"}


class OptionsGuard(options.Snapshot):
    """Set PETSc options for a test; ``restore()`` puts the database back."""

    def set(self, name, value=None):
        """``-name value`` (``name`` without the dash; ``None`` for a flag)."""
        self._database.setValue(name.lstrip("-"), None if value is None else str(value))


@pytest.fixture(autouse=True)
def _isolated_petsc_options():
    guard = OptionsGuard()
    yield
    guard.restore()


@pytest.fixture
def petsc_options():
    """Set PETSc options with ``petsc_options.set(name, value)``; they are
    removed when the test ends (``restore()`` does it earlier)."""
    guard = OptionsGuard()
    yield guard
    guard.restore()


@pytest.fixture(scope="session")
def cases_dir():
    return CASES


@pytest.fixture(scope="session")
def poiseuille_path():
    return POISEUILLE


@pytest.fixture
def out_dir(tmp_path):
    """An output directory that does not exist yet (inside tmp_path)."""
    path = tmp_path / "out"
    assert not path.exists()
    return path


def poiseuille(*overrides, h=0.125):
    """The Poiseuille case at mesh size ``h`` with ``--set``-style overrides."""
    from petgran.io import case
    return case.load(POISEUILLE, [f"mesh.h={h}", *overrides])


@pytest.fixture
def small_case():
    """Factory: ``small_case("rheology.bi=0.5", h=0.25)`` -> validated case dict."""
    return poiseuille

