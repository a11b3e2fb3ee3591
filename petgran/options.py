"""petgran's own PETSc options: read with a default, listed by ``-help``.

PETSc lists the options of its objects under -help; petsc4py offers no way
to add ours to that listing, so each option read here prints its own line
in PETSc's format when -help is given.  :func:`never_used` finds the
options a user set that nothing read (a misspelt name), with the names
read here as suggestions.
"""
import ctypes
import difflib
from contextlib import contextmanager

from petsc4py import PETSc

from .errors import InputError

PREFIX = "petgran_"
_listed = set()
_read = set()       # every petgran option name read so far (for suggestions)


def _announce(full, default, text, choices=None):
    _read.add(full)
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


def is_name(word):
    """A command-line word that names an option: a dash and a letter (a
    value such as -1e-3 does not)."""
    return word.startswith("-") and word[1:2].isalpha()


def never_used(names):
    """Of the option names given (no leading dash), those that nothing has
    read so far, each with the closest petgran option read, if any:
    [(name, suggestion or None)].  PETSc keeps a used flag per option;
    petsc4py does not expose it, so PetscOptionsUsed is called through the
    PETSc extension module, which links libpetsc.  PETSc reads -options_left
    and -options_view only at PetscFinalize: they are not checked."""
    used_flag = ctypes.CDLL(PETSc.__file__).PetscOptionsUsed
    present, left = PETSc.Options().getAll(), []     # (hasName would mark them used)
    for name in dict.fromkeys(names):
        used = ctypes.c_int(0)                       # PetscBool
        if (name in present and not name.startswith("options_")
                and used_flag(None, name.encode(), ctypes.byref(used)) == 0 and not used.value):
            left.append((name, _closest(name)))
    return left


def _closest(name):
    """The petgran option read so far whose name is closest to name, or
    None (names compared after their common prefix)."""
    def tail(full):
        return full[len(PREFIX):] if full.startswith(PREFIX) else full
    by_tail = {tail(full): full for full in sorted(_read)}
    close = difflib.get_close_matches(tail(name), by_tail, n=1, cutoff=0.7)
    return by_tail[close[0]] if close else None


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
    one process).  Yields a list that, after a block that ran through,
    holds the names of the settings nothing read (see :func:`never_used`)."""
    snapshot = Snapshot()
    database = PETSc.Options()
    for name, value in settings.items():
        database.setValue(name, value)
    unread = []
    try:
        yield unread
        unread.extend(name for name, _ in never_used(settings))
    finally:
        snapshot.restore()
