"""petgran's own PETSc options, declared as data, read under their prefix.

Every option petgran reads is declared once, at the top of the module that
reads it (:func:`declare`: name, type, default, one line of help); the
declarations are what ``petgran options`` lists, without a case or a
solve.  PETSc lists the options of its own objects under -help; petsc4py
offers no way to add ours to that listing, so each option read here also
prints its line in PETSc's format when -help is given.  Code defaults for
PETSc's own objects (the velocity KSP, TAO) are merged under their prefix
only while the object reads its options (:func:`inserted`, as Firedrake's
solvers do), so the user's database is never written.  :func:`never_used`
finds the options a user set that nothing read (a misspelt name), with the
closest declared name as a suggestion.
"""
import ctypes
import difflib
from contextlib import contextmanager
from dataclasses import dataclass

from petsc4py import PETSc

from .errors import InputError

PREFIX = "petgran_"
_listed = set()
REGISTRY = {}       # full name -> Option


@dataclass(frozen=True)
class Option:
    prefix: str
    name: str
    kind: type          # float, int, bool or str
    default: object
    text: str
    choices: tuple = None
    shown_default: str = None     # where the default depends on the problem

    @property
    def full(self):
        return self.prefix + self.name

    def describe(self):
        default = self.shown_default or _show(self.default)
        extra = f" (one of {', '.join(self.choices)})" if self.choices else ""
        return f"-{self.full} <{default}>: {self.text}{extra}"


def _show(value):
    if isinstance(value, bool):
        return "1" if value else "0"
    return f"{value:g}" if isinstance(value, float) else str(value)


def declare(prefix, name, kind, default, text, choices=None, shown_default=None):
    """Register an option; returns it (read it with :func:`read`)."""
    option = Option(prefix, name, kind, default, text, tuple(choices) if choices else None, shown_default)
    REGISTRY[option.full] = option
    return option


_GETTERS = {float: "getReal", int: "getInt", bool: "getBool", str: "getString"}
_KIND_WORDS = {float: "a number", int: "an integer", bool: "a boolean (0 or 1)", str: "a word"}


def read(option, default=None, prefix=None):
    """The value of a declared option (``default`` overrides the declared one
    where it depends on the problem; ``prefix`` where the object's prefix is
    not the declared one)."""
    prefix = option.prefix if prefix is None else prefix
    default = option.default if default is None else default
    full = prefix + option.name
    if full not in _listed and PETSc.Options().hasName("help"):
        _listed.add(full)
        PETSc.Sys.Print(f"  {Option(prefix, option.name, option.kind, default, option.text, option.choices).describe()}"
                        " (petgran)")
    try:
        value = getattr(PETSc.Options(prefix), _GETTERS[option.kind])(option.name, default)
    except PETSc.Error:
        raise InputError(f"option -{full} must be {_KIND_WORDS[option.kind]}, got "
                         f"{PETSc.Options().getString(full)!r}") from None
    if option.choices and value not in option.choices:
        raise InputError(f"option -{full} must be one of {', '.join(option.choices)}, got {value!r}")
    return value



def listing():
    """Every declared option, one line each, grouped by prefix (``petgran options``)."""
    import importlib
    for module in ("linalg.delassus", "solvers.cadoux", "solvers.inner", "solvers.interior_point",
                   "problems.creeping"):
        importlib.import_module(f"petgran.{module}")
    _listed.update(REGISTRY)             # -help: not listed again when read
    return [REGISTRY[name].describe() for name in sorted(REGISTRY, key=lambda n: (REGISTRY[n].prefix, n))]


@contextmanager
def inserted(defaults):
    """Code defaults ``{full name: value}`` put in the options database for a
    block (an object's setFromOptions and setUp) unless the user set them,
    then taken out again: the command line wins, and nothing is left behind."""
    database = PETSc.Options()
    present = database.getAll()                      # (hasName would mark the user's options used)
    added = [name for name in defaults if name not in present]
    for name in added:
        database.setValue(name, defaults[name])
    try:
        yield
    finally:
        for name in added:
            database.delValue(name)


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
    """The declared petgran option whose name is closest to name, or None
    (names compared after their common prefix)."""
    def tail(full):
        return full[len(PREFIX):] if full.startswith(PREFIX) else full
    by_tail = {tail(full): full for full in sorted(REGISTRY)}
    close = difflib.get_close_matches(tail(name), by_tail, n=1, cutoff=0.7)
    return by_tail[close[0]] if close else None


def reason_name(enum, value):
    """Name of a PETSc converged/diverged reason code."""
    for key in dir(enum):
        if not key.startswith("_") and getattr(enum, key) == value:
            return key
    return str(value)


class Snapshot:
    """The whole options database as it is now; :meth:`restore` puts it back."""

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
