"""petgran's own PETSc options: read with a default, listed by ``-help``.

PETSc lists the options of its objects under -help; petsc4py offers no way
to add ours to that listing, so each option read here prints its own line
in PETSc's format when -help is given.
"""
from contextlib import contextmanager

from petsc4py import PETSc

from .errors import InputError

_listed = set()


def _announce(full, default, text, choices=None):
    if full in _listed or not PETSc.Options().hasName("help"):
        return
    _listed.add(full)
    extra = f" (choose one of {', '.join(choices)})" if choices else ""
    PETSc.Sys.Print(f"  -{full} <{default}>: {text}{extra} (petgran)")


def get_real(prefix, name, default, text):
    _announce(prefix + name, default, text)
    return PETSc.Options(prefix).getReal(name, default)


def get_int(prefix, name, default, text):
    _announce(prefix + name, default, text)
    return PETSc.Options(prefix).getInt(name, default)


def get_bool(prefix, name, default, text):
    _announce(prefix + name, default, text)
    return PETSc.Options(prefix).getBool(name, default)


def get_choice(prefix, name, default, choices, text):
    _announce(prefix + name, default, text, choices)
    value = PETSc.Options(prefix).getString(name, default)
    if value not in choices:
        raise InputError(f"option -{prefix}{name} must be one of {', '.join(choices)}, got {value!r}")
    return value


def set_default(full_name, value):
    """Put ``-full_name value`` in the options database unless the user did."""
    options = PETSc.Options()
    if not options.hasName(full_name):
        options.setValue(full_name, value)


def reason_name(enum, value):
    """Name of a PETSc converged/diverged reason code."""
    for key in dir(enum):
        if not key.startswith("_") and getattr(enum, key) == value:
            return key
    return str(value)


class Snapshot:
    """The whole options database as it is now; :meth:`restore` puts it back.
    The whole of it: petgran writes its code defaults there
    (:func:`set_default`), and a default left behind by one solve would be a
    user's option to the next one in the same process."""

    def __init__(self):
        self._database = PETSc.Options()
        self._saved = self._database.getAll()

    def restore(self):
        current = self._database.getAll()
        for name in current:
            if name not in self._saved:
                self._database.delValue(name)
        for name, value in self._saved.items():
            if name not in current or current[name] != value:     # a flag's value is None
                self._database.setValue(name, value)


@contextmanager
def temporary(settings):
    """Set ``{name: value}`` options (no leading dash) for a block, then put
    the database back as it was (benchmarks run several configurations in
    one process)."""
    snapshot = Snapshot()
    database = PETSc.Options()
    for name, value in settings.items():
        database.setValue(name, value)
    try:
        yield
    finally:
        snapshot.restore()
