"""petgran.options.temporary: options set for a block, the database put
back, and the settings nothing read named."""
import pytest
from petsc4py import PETSc

from petgran import options


def test_temporary_restores_previous_values_and_removes_new_ones(petsc_options):
    petsc_options.set("petgran_test_kept", "1")
    database = PETSc.Options()
    with pytest.raises(RuntimeError):
        with options.temporary({"petgran_test_kept": "2", "petgran_test_new": "3"}):
            assert database.getString("petgran_test_kept") == "2"
            assert database.getString("petgran_test_new") == "3"
            raise RuntimeError("the block failed")
    assert database.getString("petgran_test_kept") == "1"
    assert not database.hasName("petgran_test_new")


def test_inserted_defaults_yield_to_the_user_and_leave_nothing_behind(petsc_options):
    petsc_options.set("petgran_test_user", "1")
    database = PETSc.Options()
    with options.inserted({"petgran_test_user": "2", "petgran_test_default": "3"}):
        assert database.getString("petgran_test_user") == "1"          # the user's value wins
        assert database.getString("petgran_test_default") == "3"
    assert database.getString("petgran_test_user") == "1"
    assert not database.hasName("petgran_test_default")


def test_a_declared_option_reads_its_default_and_checks_its_type(petsc_options):
    option = options.declare("petgran_", "test_typed", int, 4, "a test option")
    assert options.read(option) == 4 and options.read(option, default=7) == 7
    petsc_options.set("petgran_test_typed", "many")
    with pytest.raises(options.InputError, match="-petgran_test_typed must be an integer"):
        options.read(option)
    assert "-petgran_test_typed <4>: a test option" == option.describe()


def test_temporary_puts_back_a_flag_removed_inside_the_block(petsc_options):
    petsc_options.set("petgran_test_flag")
    database = PETSc.Options()
    with options.temporary({}):
        database.delValue("petgran_test_flag")
    assert database.hasName("petgran_test_flag")


def test_temporary_names_the_settings_nothing_read():
    with options.temporary({"petgran_test_read": "1", "petgran_test_misspelt": "2"}) as unread:
        assert options.read(options.declare("petgran_", "test_read", int, 0, "a test option")) == 1
        assert unread == []                     # filled once the block has run
    assert unread == ["petgran_test_misspelt"]
