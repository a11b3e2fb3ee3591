"""Case files: a scene as data (TOML), validated where values enter.

A case has the tables ``[mesh]`` (``kind`` + generator parameters),
``[discretisation]`` (``element``), ``[rheology]`` (``mu``, ``bi``, ``re``,
``bulk``), ``[forcing]`` (``gravity``), ``[boundary.NAME]`` (``ux``, ``uy``:
Dirichlet components; ``traction`` (a vector, or ``"reference"``: σ_ext n
from the closed form of ``[reference]``), ``pressure``: surface forces; a mesh
boundary not listed is traction-free), ``[reference]`` (``kind``: a closed
form to measure errors against), ``[viscosity]`` (``law = "strain_rate"``:
η = |D(u)| in place of 1/Re, by a fixed point from η = 1/Re with
``relaxation``, ``tol``, ``max_it``, ``rigid``: the Bagnold scene, §6.1.3),
``[report]`` (``forces``, ``fluxes``: lists of boundary names whose force
from the grains and flux ∫ u·n a creeping run reports), ``[time]`` (``dt``,
``final_time``, ``steady_window``, ``steady_tol``, ``output_every``, ``checkpoint_every``:
an inertial run, §5, where ``re = inf`` is allowed: 1/Re = 0), ``[mu_i]`` (``mu_s``, ``delta_mu``, ``i0``,
``grain`` = d_p/L: the μ(I) rheology, §6.2.2) and ``[solver]`` (``tol``, ``residual``,
``max_it``: the stopping test, and ``options``: raw PETSc options; the
command line overrides both).  ``--set table.key=value``
overrides a value (TOML syntax for the value).
"""
import copy
import math
import shlex
import tomllib

from .. import meshes
from ..fem.elements import ELEMENT_PAIRS, velocity_components
from ..errors import InputError
from ..fem.reference import REFERENCES, STRESSES
from ..rheology.law import RESIDUALS
from ..rheology.mu_of_i import MuOfI

SCHEMA = {
    "title": None,
    "mesh": None,            # keys depend on the mesh kind
    "discretisation": {"element"},
    "rheology": {"mu", "bi", "re", "bulk"},
    "forcing": {"gravity"},
    "boundary": None,        # one table per boundary name
    "reference": {"kind"},
    "solver": {"options", "tol", "residual", "max_it"},
    "time": {"dt", "final_time", "steady_window", "steady_tol", "output_every", "checkpoint_every"},
    "mu_i": {"mu_s", "delta_mu", "i0", "grain"},
    "viscosity": {"law", "relaxation", "tol", "max_it", "rigid"},
    "report": {"forces", "fluxes"},
}
VISCOSITY_LAWS = ("constant", "strain_rate")
VISCOSITY_DEFAULTS = {"law": "constant", "relaxation": 0.5, "tol": 1e-4, "max_it": 50, "rigid": 1e-3}
TIME_DEFAULTS = {"steady_window": 1.0, "steady_tol": 1e-3, "output_every": 10, "checkpoint_every": 10}
# [solver] keys that are defaults of petgran options (the command line wins)
SOLVER_OPTIONS = {"tol": "petgran_tol", "residual": "petgran_residual", "max_it": "petgran_max_it"}
BOUNDARY_KEYS = {*velocity_components(3), "traction", "pressure"}
DEFAULTS = {
    "discretisation": {"element": "P2-P1d"},
    "rheology": {"mu": 0.0, "bi": 0.0, "re": 1.0, "bulk": 1.0},
    "forcing": {"gravity": [0.0, -1.0]},
    "boundary": {},
    "solver": {"options": ""},
}


def _check_keys(table, allowed, where):
    for key in table:
        if key not in allowed:
            raise InputError(f"unknown key {where + key!r}; known keys: {', '.join(sorted(allowed))}")


def _mesh_keys(kind):
    return {"kind"} | set(meshes.parameters(kind))


def _number(table, key, where):
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{where}{key} must be a finite number, got {value!r}")
    return float(value)


def validate(case):
    """Check every key and value; returns the case with defaults filled in."""
    _check_keys(case, SCHEMA, "")
    full = copy.deepcopy(DEFAULTS)
    for table, values in case.items():
        if isinstance(full.get(table), dict) and isinstance(values, dict):
            full[table].update(values)
        else:
            full[table] = values
    if "mesh" not in full:
        raise InputError("the case has no [mesh] table")
    for table in ("mesh", "boundary"):
        if not isinstance(full[table], dict):
            raise InputError(f"{table} must be a table, got {full[table]!r}")
    kind = full["mesh"].get("kind")
    _check_keys(full["mesh"], _mesh_keys(kind), "mesh.")
    for key, value in full["mesh"].items():
        if key != "kind":
            full["mesh"][key] = meshes.check_value(kind, key, value)
    for table in ("discretisation", "rheology", "forcing", "reference", "solver", "time", "mu_i", "viscosity",
                  "report"):
        if table in full:
            if not isinstance(full[table], dict):
                raise InputError(f"{table} must be a table")
            _check_keys(full[table], SCHEMA[table], f"{table}.")
    element = full["discretisation"]["element"]
    if element not in ELEMENT_PAIRS:
        raise InputError(f"unknown element pair {element!r}; known pairs: {', '.join(ELEMENT_PAIRS)}")
    rheo = full["rheology"]
    purely_plastic = rheo.get("re") == math.inf          # 1/Re = 0 (Remark 2)
    if purely_plastic and "time" not in full:
        raise InputError("rheology.re = inf (1/Re = 0, purely plastic: Remark 2) needs inertia, a [time] "
                         "table: without the viscous term a creeping flow has no unique velocity")
    for key in rheo:
        if not (key == "re" and purely_plastic):
            rheo[key] = _number(rheo, key, "rheology.")
    if rheo["mu"] < 0:
        raise InputError(f"friction coefficient rheology.mu must be non-negative, got {rheo['mu']}")
    if rheo["bi"] < 0:
        raise InputError(f"Bingham number rheology.bi must be non-negative, got {rheo['bi']}")
    if not rheo["re"] > 0:
        raise InputError(f"Reynolds number rheology.re must be positive, got {rheo['re']}")
    if rheo["bulk"] < 0:
        raise InputError(f"bulk parameter rheology.bulk must be non-negative, got {rheo['bulk']}")
    gravity = full["forcing"]["gravity"]
    if (not isinstance(gravity, list) or len(gravity) not in (2, 3)
            or not all(isinstance(g, (int, float)) and not isinstance(g, bool) and math.isfinite(g)
                       for g in gravity)):
        raise InputError(f"forcing.gravity must be a list of 2 (or, in 3D, 3) finite numbers, got {gravity!r}")
    if "reference" in full:
        kind = full["reference"].get("kind")
        if kind not in REFERENCES:
            raise InputError(f"unknown reference kind {kind!r}; known: {', '.join(REFERENCES)}")
    for name, bc in full["boundary"].items():
        if not isinstance(bc, dict):
            raise InputError(f"boundary.{name} must be a table")
        _check_keys(bc, BOUNDARY_KEYS, f"boundary.{name}.")
        for key in (*velocity_components(3), "pressure"):
            if key in bc:
                bc[key] = _number(bc, key, f"boundary.{name}.")
        if "traction" in bc:
            _check_traction(full, name, bc["traction"])
    if "viscosity" in full:
        _validate_viscosity(full)
    for key, names in full.get("report", {}).items():
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise InputError(f"report.{key} must be a list of boundary names, got {names!r}")
    if "report" in full and "time" in full:
        raise InputError("[report] is reported by creeping runs; an inertial run reports its discharge")
    if "time" in full:
        _validate_time(full)
    if "mu_i" in full:
        if "time" not in full:
            raise InputError("[mu_i] needs a [time] table: mu(I) is evaluated explicitly at every time step")
        for key in sorted(SCHEMA["mu_i"]):
            if key not in full["mu_i"]:
                raise InputError(f"mu_i.{key} is missing; [mu_i] needs {', '.join(sorted(SCHEMA['mu_i']))}")
            full["mu_i"][key] = _number(full["mu_i"], key, "mu_i.")
        MuOfI(**full["mu_i"])                   # its ranges
    solver = full["solver"]
    if not isinstance(solver["options"], str):
        raise InputError("solver.options must be a string of PETSc options")
    if "tol" in solver:
        solver["tol"] = _number(solver, "tol", "solver.")
        if not solver["tol"] > 0:
            raise InputError(f"solver.tol must be positive, got {solver['tol']}")
    if "residual" in solver and solver["residual"] not in RESIDUALS:
        raise InputError(f"solver.residual must be one of {', '.join(RESIDUALS)}, got {solver['residual']!r}")
    if "max_it" in solver and (isinstance(solver["max_it"], bool) or not isinstance(solver["max_it"], int)
                               or solver["max_it"] < 0):
        raise InputError(f"solver.max_it must be a non-negative integer, got {solver['max_it']!r}")
    return full


def _check_traction(full, name, traction):
    if traction == "reference":
        kind = full.get("reference", {}).get("kind")
        if kind not in STRESSES:
            raise InputError(f'boundary.{name}.traction = "reference" needs a [reference] kind with a stress '
                             f"field ({', '.join(STRESSES)}), got {kind!r}")
        return
    dim = len(full["forcing"]["gravity"])
    if (not isinstance(traction, list) or len(traction) != dim
            or not all(isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t)
                       for t in traction)):
        raise InputError(f'boundary.{name}.traction must be a list of {dim} finite numbers or "reference", '
                         f"got {traction!r}")


def _validate_viscosity(full):
    """[viscosity]: a law of VISCOSITY_LAWS, 0 < relaxation <= 1, tol > 0, 0 <= rigid < 1, max_it >= 1;
    creeping only."""
    viscosity = {**VISCOSITY_DEFAULTS, **full["viscosity"]}
    if viscosity["law"] not in VISCOSITY_LAWS:
        raise InputError(f"viscosity.law must be one of {', '.join(VISCOSITY_LAWS)}, got {viscosity['law']!r}")
    if "time" in full and viscosity["law"] != "constant":
        raise InputError("viscosity.law = \"strain_rate\" is a creeping-flow fixed point: no [time] table with it")
    for key in ("relaxation", "tol", "rigid"):
        viscosity[key] = _number(viscosity, key, "viscosity.")
    if not 0.0 <= viscosity["rigid"] < 1.0:
        raise InputError(f"viscosity.rigid must be in [0, 1), got {viscosity['rigid']}")
    if not 0.0 < viscosity["relaxation"] <= 1.0:
        raise InputError(f"viscosity.relaxation must be in (0, 1], got {viscosity['relaxation']}")
    if not viscosity["tol"] > 0:
        raise InputError(f"viscosity.tol must be positive, got {viscosity['tol']}")
    if isinstance(viscosity["max_it"], bool) or not isinstance(viscosity["max_it"], int) or viscosity["max_it"] < 1:
        raise InputError(f"viscosity.max_it must be a positive integer, got {viscosity['max_it']!r}")
    full["viscosity"] = viscosity


def _validate_time(full):
    """[time]: dt > 0, final_time > dt, steady_window >= dt, steady_tol > 0, output and checkpoint periods >= 1."""
    time = {**TIME_DEFAULTS, **full["time"]}
    for key in ("dt", "final_time"):
        if key not in time:
            raise InputError(f"time.{key} is missing; [time] needs dt and final_time")
    for key in ("dt", "final_time", "steady_window", "steady_tol"):
        time[key] = _number(time, key, "time.")
    if not time["dt"] > 0:
        raise InputError(f"time step time.dt must be positive, got {time['dt']}")
    if not time["final_time"] >= time["dt"]:
        raise InputError(f"time.final_time must be at least one step (dt = {time['dt']}), got {time['final_time']}")
    if not time["steady_window"] >= time["dt"]:
        raise InputError(f"time.steady_window must be at least dt, got {time['steady_window']}")
    if not time["steady_tol"] > 0:
        raise InputError(f"time.steady_tol must be positive, got {time['steady_tol']}")
    for key in ("output_every", "checkpoint_every"):
        if isinstance(time[key], bool) or not isinstance(time[key], int) or time[key] < 1:
            raise InputError(f"time.{key} must be a positive integer (steps), got {time[key]!r}")
    full["time"] = time


def solver_options(case):
    """The PETSc option words of the case's [solver] table: its stopping-test
    keys first, then its raw options (the command line comes after both)."""
    solver = case["solver"]
    words = []
    for key, name in SOLVER_OPTIONS.items():
        if key in solver:
            words += [f"-{name}", str(solver[key])]
    return words + shlex.split(solver["options"])


def _parse_value(text):
    try:
        return tomllib.loads(f"value = {text}")["value"]
    except tomllib.TOMLDecodeError:
        return text


def apply_override(case, assignment):
    """``table.key=value`` (TOML value syntax; bare words are strings)."""
    if "=" not in assignment:
        raise InputError(f"--set expects table.key=value, got {assignment!r}")
    path, text = assignment.split("=", 1)
    keys = path.strip().split(".")
    if len(keys) < 2 or keys[0] not in SCHEMA:
        raise InputError(f"unknown key {path!r} in --set; tables: {', '.join(k for k in SCHEMA if k != 'title')}")
    node = case
    for key in keys[:-1]:
        node = node.setdefault(key, {})
        if not isinstance(node, dict):
            raise InputError(f"--set {path}: {key} is not a table")
    node[keys[-1]] = _parse_value(text.strip())


def load(path, overrides=()):
    """Read, override and validate a case file."""
    try:
        with open(path, "rb") as handle:
            case = tomllib.load(handle)
    except FileNotFoundError:
        raise InputError(f"case file {path!r} not found") from None
    except IsADirectoryError:
        raise InputError(f"case file {path!r} is a directory") from None
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"case file {path!r} is not valid TOML: {err}") from None
    for assignment in overrides:
        apply_override(case, assignment)
    return validate(case)
