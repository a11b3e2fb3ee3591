"""Command line: ``petgran run CASE.toml [--set key=value …] [--out DIR] [PETSc options]``,
``petgran options``, ``petgran --help``.

Every failure ends with one line on stderr, printed by rank 0 alone, and an
exit status: 2 bad input (checked before any work, ``--out`` included), 3 a
solver that did not converge (the line says why and which setting would
help), 4 a PETSc error, 130 an interrupt (Ctrl-C; 143 for SIGTERM), with no
traceback.  An option the user set that nothing read (a misspelt name) is
named at the end, with the closest petgran option.
"""
import os
import signal
import sys
import threading
import time

from .errors import ConvergenceError, InputError, petsc_message

USAGE = """usage: petgran run CASE.toml [--set table.key=value ...] [--out DIR] [--quiet] [--restart]
                   [PETSc options]
       petgran options      petgran's own PETSc options, their defaults and meaning
       petgran --help       this text

  --set table.key=value   override a case value (TOML syntax), e.g. --set rheology.bi=0.3
  --out DIR               output directory (default out/<case name>); replaced as a whole
  --quiet                 no progress line per time step (cases with a [time] table)
  --restart               continue the interrupted time-dependent run of --out from its last checkpoint
  PETSc options           any -option [value]; petgran's own start with -petgran_
                          (petgran options lists them; -help also sets up the case and lists
                          PETSc's options of its solvers, without solving)
exit status: 0 success, 2 bad input, 3 solver did not converge, 4 PETSc error, 130 interrupted"""

# the rank of this process before PETSc is initialised (mpiexec's environment)
_RANK_VARIABLES = ("OMPI_COMM_WORLD_RANK", "PMI_RANK", "PMIX_RANK")


def _rank():
    return next((int(os.environ[v]) for v in _RANK_VARIABLES if v in os.environ), 0)


def _say(kind, message):
    if _rank() == 0:
        print(f"petgran: {kind}: {message}", file=sys.stderr, flush=True)


def _parse(argv):
    case_path, sets, out, petsc_args, flags = None, [], None, [], set()
    args = iter(argv)
    for arg in args:
        if arg in ("--quiet", "--restart"):
            flags.add(arg[2:])
        elif arg in ("--set", "--out"):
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
    return case_path, sets, out, petsc_args, flags


STOPS = {signal.SIGINT, signal.SIGTERM}


def _interrupted(signum):
    """Ctrl-C or SIGTERM: one line, the staging removed, no PETSc teardown
    (an exception unwinding through PETSc's Python callbacks ends in a SEGV)."""
    from .io import output
    output.discard_staging()
    _say("interrupted", f"{signal.Signals(signum).name}; nothing written")
    os._exit(128 + signum)


def _watch_for_stops():
    """Ctrl-C and SIGTERM taken by a thread of their own: blocked in every
    other thread (those MPI and PETSc start later inherit the mask, and
    PETSc's own handlers never see them), so a rank waiting in an MPI call
    for a peer that has stopped still stops at once (under mpiexec,
    mpiexec's SIGKILL a second later ended such a rank without a word)."""
    signal.pthread_sigmask(signal.SIG_BLOCK, STOPS)
    threading.Thread(target=lambda: _interrupted(signal.sigwait(STOPS)), daemon=True).start()


def _print(text):
    """Print to stdout; a reader that stops early (``petgran --help | head``) ends it quietly."""
    try:
        print(text, flush=True)
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())   # nothing more to flush at exit


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help", "help") or argv[:2] == ["run", "--help"]:
        _print(USAGE)
        return 0
    if argv[0] == "options":
        from . import options
        signal.signal(signal.SIGPIPE, signal.SIG_IGN)    # Python's disposition, which PETSc's took: EPIPE
        _print("\n".join(options.listing()) + "\nthe velocity solve takes any KSP/PC option under -petgran_A_, "
               "the inner solver any TAO option under -petgran_inner_tao_, "
               "the primal-dual interior point's LU any KSP/PC option under -petgran_pd_ (the start's Cholesky "
               "of A with the augmented system under -petgran_pd_start_)")
        return 0
    _watch_for_stops()
    try:
        if argv[0] != "run":
            raise InputError(f"unknown command {argv[0]!r} (commands: run, options; see petgran --help)")
        case_path, sets, out, petsc_args, flags = _parse(argv[1:])
        from .io import case as cases, output
        case = cases.load(case_path, sets)
        if "restart" in flags and "time" not in case:
            raise InputError("--restart continues a time-dependent run: the case has no [time] table")
        out = output.check_target(out or os.path.join("out", os.path.splitext(os.path.basename(case_path))[0]))
    except InputError as err:
        _say("error", err)
        return 2

    import petsc4py
    user_options = cases.solver_options(case) + petsc_args
    petsc4py.init([sys.argv[0], *user_options])
    from petsc4py import PETSc
    if PETSc.Options().hasName("help"):
        status = _help(case)
    elif "time" in case:
        status = _run_transient(case, out, flags)
    else:
        status = _run(case, out)
    note = _never_used(user_options) if status in (0, 3) else ""   # a run cut short reads less
    if note:
        _say("warning", note)
    return status


def _failure(run):
    """The exit status of run(), with its failure told in one line."""
    from petsc4py import PETSc
    try:
        return run()
    except (InputError, ValueError) as err:
        _say("error", err)
        return 2
    except ConvergenceError as err:
        _say("not converged", err)
        return 3
    except PETSc.Error as err:
        _say("PETSc error", petsc_message(err))
        return 4


def _run(case, out):
    """Solve and write the case; the exit status."""
    from .run import run_case

    def run():
        start = time.perf_counter()
        summary = run_case(case, out)
        stats = summary["solver"]
        shown = ", ".join(f"{k} error {v:.3e}" for k, v in summary.get("errors", {}).items())
        viscosity = (f"{stats['viscosity_iterations']} viscosity iterations ({stats['viscosity_stop']}) and "
                     if "viscosity_iterations" in stats else "")
        last = " in the last" if viscosity else ""
        if _rank() == 0:
            loop = "interior-point" if stats.get("primal_dual_form") == "coulomb" else "fixed-point"
            work = (f"{stats['fixed_point_iterations']} {loop} iterations{last} ({stats['factorisations']} "
                    "factorisations, " if stats.get("solver") == "primal_dual" else
                    f"{stats['fixed_point_iterations']} fixed-point iterations{last} "
                    f"({stats['delassus_products']} Delassus products, ")
            before = stats.get("handed_over")
            handed = ""
            if before:
                from .problems.creeping import how_it_stopped
                handed = (f" after the first-order solver {how_it_stopped(before['budget_spent'])} at "
                          f"{before['residual']:.2e} "
                          f"({before['fixed_point_iterations']} fixed-point iterations, "
                          f"{before['delassus_products']} Delassus products)")
            if "primal_dual_failure" in stats:
                handed += ", the primal-dual interior point failing there, and the first-order path resumed"
            print(f"petgran: converged in {viscosity}{work}"
                  f"{stats['stopping_residual_kind'].replace('_', '-')} residual "
                  f"{stats['stopping_residual']:.2e} < {stats['stopping_test']['tol']:.0e}){handed} in "
                  f"{time.perf_counter() - start:.2f} s" + (f"; {shown}" if shown else "") + f"; wrote {out}")
        return 0
    return _failure(run)


def _run_transient(case, out, flags):
    """Time-step and write the case; the exit status."""
    from .run import run_transient

    def run():
        start = time.perf_counter()
        summary = run_transient(case, out, quiet="quiet" in flags, restart="restart" in flags)
        record = summary["time"]
        if _rank() == 0:
            print(f"petgran: {record['ended']} after {record['steps']} steps (t = {record['time']:.3f}), "
                  f"discharge rate {record['discharge']:.4f} ± {record['discharge_std']:.4f} (the last window's "
                  f"mean), {record['cost_at_the_end']['mean_delassus_products']:.0f} Delassus products per step "
                  f"there, in {time.perf_counter() - start:.1f} s; wrote {out}")
        return 0
    return _failure(run)


def _help(case):
    """-help: petgran's options, then the case set up (not solved) so that
    PETSc lists the options of its solvers."""
    from . import options
    from .problems.creeping import CreepingProblem, distribute_case

    def run():
        if _rank() == 0:
            print("petgran's options (petgran options lists them without a case):\n  "
                  + "\n  ".join(options.listing()))
        disc, numbering, system = distribute_case(case)
        CreepingProblem(disc, system, case["rheology"], numbering=numbering).destroy()
        system.destroy()
        return 0
    return _failure(run)


def _never_used(words):
    """The warning about options nothing read, or '' if all were read."""
    from . import options
    names = [w.lstrip("-") for w in words if options.is_name(w)]
    left = [(name, close) for name, close in options.never_used(names) if name != "help"]
    if not left:
        return ""
    shown = ", ".join(f"-{name}" + (f" (did you mean -{close}?)" if close else "") for name, close in left)
    return f"not read by this run (misspelt, or not used by the chosen solver): {shown}"


if __name__ == "__main__":
    sys.exit(main())
