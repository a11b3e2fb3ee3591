"""Command line: ``petgran run CASE.toml [--set key=value …] [--out DIR] [PETSc options]``.

Input errors end with one line on stderr and exit status 2; a solver that
does not converge says why and exits with status 3; nothing is written
unless the run succeeded.  An option the user set that nothing read (a
misspelt name) is named at the end, with the closest petgran option.
"""
import os
import shlex
import sys
import time

from .errors import ConvergenceError, InputError

USAGE = """usage: petgran run CASE.toml [--set table.key=value ...] [--out DIR] [PETSc options]

  --set table.key=value   override a case value (TOML syntax), e.g. --set rheology.bi=0.3
  --out DIR               output directory (default out/<case name>)
  PETSc options           any -option [value]; petgran's own start with -petgran_
                          (-help lists them with PETSc's)
exit status: 0 success, 2 bad input, 3 solver did not converge, 4 PETSc error"""


def _parse(argv):
    if not argv or argv[0] in ("-h", "--help") or argv[:2] == ["run", "--help"]:
        return None
    if argv[0] != "run":
        raise InputError(f"unknown command {argv[0]!r} (the command is 'run')")
    case_path, sets, out, petsc_args = None, [], None, []
    args = iter(argv[1:])
    for arg in args:
        if arg in ("--set", "--out"):
            value = next(args, None)
            if value is None:
                raise InputError(f"{arg} needs a value")
            if arg == "--set":
                sets.append(value)
            else:
                out = value
        elif arg.startswith("--set="):
            sets.append(arg[len("--set="):])
        elif arg.startswith("--out="):
            out = arg[len("--out="):]
        elif arg.startswith("--"):
            raise InputError(f"unknown argument {arg!r}")
        elif arg.startswith("-") or case_path is not None:
            petsc_args.append(arg)
        else:
            case_path = arg
    if case_path is None:
        raise InputError("no case file given")
    return case_path, sets, out, petsc_args


def _fail(kind, message, status):
    print(f"petgran: {kind}: {message}", file=sys.stderr)
    return status


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        parsed = _parse(argv)
        if parsed is None:
            print(USAGE)
            return 0
        case_path, sets, out, petsc_args = parsed
        from . import case as cases
        case = cases.load(case_path, sets)
    except InputError as err:
        return _fail("error", err, 2)

    import petsc4py
    user_options = shlex.split(case["solver"]["options"]) + petsc_args
    petsc4py.init([sys.argv[0]] + user_options)
    from petsc4py import PETSc
    out = out or os.path.join("out", os.path.splitext(os.path.basename(case_path))[0])
    status = _run(case, out)
    note = _never_used(user_options)
    if note and PETSc.COMM_WORLD.getRank() == 0:
        print(f"petgran: warning: {note}", file=sys.stderr)
    return status


def _run(case, out):
    """Solve and write the case; the exit status."""
    from petsc4py import PETSc
    from .run import run_case
    try:
        start = time.perf_counter()
        summary = run_case(case, out)
        if PETSc.COMM_WORLD.getRank() == 0:
            stats = summary["solver"]
            errors = summary.get("errors", {})
            shown = ", ".join(f"{k} error {v:.3e}" for k, v in errors.items())
            print(f"petgran: converged in {stats['fixed_point_iterations']} fixed-point iterations "
                  f"({stats['delassus_products']} Delassus products, "
                  f"{stats['stopping_residual_kind'].replace('_', '-')} residual "
                  f"{stats['stopping_residual']:.2e}) in {time.perf_counter() - start:.2f} s"
                  + (f"; {shown}" if shown else "") + f"; wrote {out}")
        return 0
    except (InputError, ValueError) as err:
        return _fail("error", err, 2)
    except ConvergenceError as err:
        return _fail("not converged", err, 3)
    except PETSc.Error as err:
        return _fail("PETSc error", _petsc_message(err), 4)


def _never_used(words):
    """The warning about options nothing read, or '' if all were read."""
    from . import options
    names = [w.lstrip("-") for w in words if options.is_name(w)]
    left = options.never_used(names)
    if not left:
        return ""
    shown = ", ".join(f"-{name}" + (f" (did you mean -{close}?)" if close else "") for name, close in left)
    return f"not read by this run (misspelt, or not used by the chosen solver): {shown}"


def _petsc_message(err):
    """PETSc's own last message line and the error code, on one line."""
    lines = [line.split("]", 1)[-1].strip() for line in str(err).splitlines() if line.strip()]
    code = lines[0] if lines else "unknown error"
    return f"{lines[-1]} ({code})" if len(lines) > 1 else code


if __name__ == "__main__":
    sys.exit(main())
