"""The primal-dual interior point against the first-order path and Clarabel, on the silo.

    python scripts/primal_dual.py --out bench/primal_dual [--quick]

Runs ``cases/silo_creeping.toml`` (μ = 0.5, Re = 1, Table 2) with
``-petgran_solver primal_dual`` at FB < 1e-6 on Meshes 1-3 beside the
first-order path (folded ADMM) at FB < 1e-2, in the same run; Mesh 3 at μ = 0.1
and 0.25 (how the stall depends on μ); Mesh 1 at FB < 1e-4 with both
interior points (petgran's and Clarabel's Alg. 3) and the first-order path; and
the hard cases at FB < 1e-6 on Mesh 1 (μ = 0.9 and 1, Re = 1000 and
0.001, two ranks); then issue 17's robustness cases with the solver that
converges there (the Cadoux form at μ = 0.9 and 1, the Coulomb form on
Bingham silos and a jittered Bingham Poiseuille; Meshes 1-3, two ranks on
Mesh 1) beside the first-order path and Clarabel; then the default
(``auto``: the first-order path handed over to the interior point where it
stagnates) beside both alone; friction with cohesion (μ = 0.5, Bi = 0.1-0.3);
the Coulomb form across μ on Meshes 1-3, and on Mesh 1 with P2-P1d and P2-P1.
Writes OUT/primal_dual.md and .json: per run the
iterations, the factorisations, Delassus products or Clarabel iterations,
the solve time and the residual reached, or why it stopped (robustness
rows in OUT/robustness.md, the default's in OUT/auto.md, cohesion's in
OUT/cohesion.md, the μ sweep's in OUT/friction.md; --part picks one table;
``--part mesh4`` and ``--part limits``, not in the others, run Mesh 4's cases
into OUT/mesh4.md and the μ limit per mesh, Meshes 1-4, into OUT/limits.md).
--quick: Meshes 1-2 only.
"""
import argparse
import json
import os
import re
import subprocess
import sys

import petgran  # noqa: F401  (first: one BLAS thread, see petgran/__init__.py)
import numpy as np

from petgran.io.output import machine

CASE = "cases/silo_creeping.toml"
POISEUILLE = "cases/poiseuille.toml"
MESHES = {1: 670, 2: 2703, 3: 10403}
MESH4 = 41509                              # its own part (--part mesh4): 15-20 minutes
# per mesh, the μ last reached and the first not by the Coulomb form at FB 1e-6 (P2-P1d; one run each,
# bench/primal_dual/notes.md §24); --part limits runs both sides: about 10 minutes
LIMITS = {1: (0.57, 0.58), 2: (0.44, 0.45), 3: (0.36, 0.375), 4: (0.225, 0.25)}
MPIEXEC = ["mpiexec", "-n", "2"]
MPI_ENV = {"OMPI_ALLOW_RUN_AS_ROOT": "1", "OMPI_ALLOW_RUN_AS_ROOT_CONFIRM": "1",
           "OMPI_MCA_rmaps_base_oversubscribe": "1"}


def run(name, out, sets=(), opts=(), ranks=1, case=CASE):
    """One ``petgran run``; its summary's figures (or its failure)."""
    directory = os.path.join(out, "runs", name)
    command = [sys.executable, "-m", "petgran.cli", "run", case, "--out", directory]
    for assignment in sets:
        command += ["--set", assignment]
    command += list(opts)
    if ranks > 1:
        command = MPIEXEC + command
    done = subprocess.run(command, capture_output=True, text=True, env={**os.environ, **MPI_ENV})
    try:
        with open(os.path.join(directory, "summary.json")) as f:
            summary = json.load(f)
    except FileNotFoundError:           # a run killed before it wrote anything: its stderr says why
        summary = {}
    solver = summary.get("solver", {})
    row = {"name": name, "ranks": ranks, "options": " ".join(opts), "sets": list(sets),
           "status": done.returncode,
           "message": (done.stdout.strip() or done.stderr.strip() or f"exit {done.returncode}").splitlines()[-1],
           "solver": solver.get("solver") or (opts[list(opts).index("-petgran_solver") + 1]
                                              if "-petgran_solver" in opts else "projected_gradient"),
           "iterations": solver.get("fixed_point_iterations"),
           "factorisations": solver.get("factorisations"), "delassus_products": solver.get("delassus_products"),
           "interior_point_iterations": solver.get("interior_point_iterations"),
           "residual": solver.get("stopping_residual"), "solve_seconds": summary.get("timings", {}).get("solve"),
           "handed_over": solver.get("handed_over"), "form": solver.get("primal_dual_form"),
           "resumed": "primal_dual_failure" in solver}
    if done.returncode != 0:           # a failure's summary has no statistics: its message has them
        reached = re.search(r"residual ([0-9.e+-]+) > .* after (\d+) iterations", row["message"])
        if reached:
            row["residual"], row["iterations"] = float(reached.group(1)), int(reached.group(2))
    print(f"{name:40s} status {row['status']} iterations {row['iterations']} residual {row['residual']} "
          f"solve {row['solve_seconds']}", flush=True)
    return row


def robustness(out, quick):
    """Issue 17's hard cases by the solver that converges there: nearly rigid
    silos (μ = 0.9, 1) with the Cadoux form, Bingham silos (μ = 0, Bi = 0.95,
    0.99) and the jittered Bingham Poiseuille with the Coulomb form, at 1e-6
    (FB, or AC where FB is not defined); the first-order path beside them on Mesh 1;
    μ = 0.7, between, where none converges."""
    # a budget of 10 fixed-point iterations (2 where it converges): a stagnating Mesh 3 would take 30 minutes
    cadoux = ["-petgran_solver", "primal_dual", "-petgran_pd_form", "cadoux", "-petgran_tol", "1e-6",
              "-petgran_max_it", "10"]
    coulomb_ac = ["-petgran_solver", "primal_dual", "-petgran_residual", "alart_curnier", "-petgran_tol", "1e-6"]
    first_ac = FIRST_ORDER + ["-petgran_residual", "alart_curnier", "-petgran_tol", "1e-6"]
    rows = []
    meshes = [m for m in MESHES if not (quick and m > 2)]
    for mu in (1.0, 0.9):
        for mesh in meshes:
            rows.append(run(f"mesh {mesh}, mu {mu}, Cadoux form, FB 1e-6", out,
                            [f"mesh.vertices={MESHES[mesh]}", f"rheology.mu={mu}"], cadoux))
        rows.append(run(f"mesh 1, mu {mu}, Cadoux form, FB 1e-6, 2 ranks", out,
                        [f"mesh.vertices={MESHES[1]}", f"rheology.mu={mu}"], cadoux, ranks=2))
        rows.append(run(f"mesh 1, mu {mu}, Clarabel (Alg. 3), FB 1e-6", out,
                        [f"mesh.vertices={MESHES[1]}", f"rheology.mu={mu}"],
                        ["-petgran_solver", "interior_point", "-petgran_tol", "1e-6"]))
    for bi in (0.95, 0.99):
        bingham = ["rheology.mu=0.0", f"rheology.bi={bi}"]
        for mesh in meshes:
            rows.append(run(f"mesh {mesh}, Bingham Bi {bi}, primal-dual, AC 1e-6", out,
                            [f"mesh.vertices={MESHES[mesh]}"] + bingham, coulomb_ac))
        rows.append(run(f"mesh 1, Bingham Bi {bi}, primal-dual, AC 1e-6, 2 ranks", out,
                        [f"mesh.vertices={MESHES[1]}"] + bingham, coulomb_ac, ranks=2))
        rows.append(run(f"mesh 1, Bingham Bi {bi}, first-order, AC 1e-6", out,
                        [f"mesh.vertices={MESHES[1]}"] + bingham, first_ac))
    between = [f"mesh.vertices={MESHES[1]}", "rheology.mu=0.7"]      # where no solver here converges
    rows.append(run("mesh 1, mu 0.7, Cadoux form, FB 1e-6", out, between, cadoux))
    rows.append(run("mesh 1, mu 0.7, Clarabel (Alg. 3), FB 1e-6", out, between,
                    ["-petgran_solver", "interior_point", "-petgran_tol", "1e-6"]))
    rows.append(run("mesh 1, mu 0.7, primal-dual, FB 1e-6", out, between,
                    ["-petgran_solver", "primal_dual", "-petgran_pd_form", "coulomb", "-petgran_tol", "1e-6"]))
    jitter = ["mesh.jitter=0.3"]
    rows.append(run("Poiseuille Bi 0.3, jitter 0.3, primal-dual, AC 1e-6", out, jitter, coulomb_ac, case=POISEUILLE))
    rows.append(run("Poiseuille Bi 0.3, jitter 0.3, first-order, AC 1e-6", out, jitter, first_ac, case=POISEUILLE))
    return rows


def hand_over(out, quick):
    """The default (-petgran_solver auto) beside the first-order path alone
    and the interior point alone, one after the other in the same run: where
    the first-order path converges (auto is it), where it stagnates or
    spends -petgran_auto_products and hands over, the cylinder's and
    Bagnold's shipped cases, and the cylinder handed over early, where the
    interior point fails and the first-order path resumes."""
    mesh1, mesh2 = [f"mesh.vertices={MESHES[1]}"], [f"mesh.vertices={MESHES[2]}"]
    fb = lambda tol: ["-petgran_tol", tol]                                      # noqa: E731
    runs = [("mesh 1, FB 1e-2", mesh1, fb("1e-2"), CASE), ("mesh 1, FB 1e-4", mesh1, fb("1e-4"), CASE),
            ("mesh 1, mu 1, FB 1e-6", mesh1 + ["rheology.mu=1.0"], fb("1e-6"), CASE),
            ("mesh 1, Bingham Bi 0.95, AC 1e-6", mesh1 + ["rheology.mu=0.0", "rheology.bi=0.95"],
             ["-petgran_residual", "alart_curnier"] + fb("1e-6"), CASE),
            ("cylinder, FB 1e-3", [], [], "cases/cylinder.toml"), ("Bagnold, FB 1e-4", [], [], "cases/bagnold.toml")]
    if not quick:
        runs[2:2] = [("mesh 2, FB 1e-3", mesh2, fb("1e-3"), CASE),
                     ("mesh 2, mu 1, FB 1e-6", mesh2 + ["rheology.mu=1.0"], fb("1e-6"), CASE)]
    rows = []
    for label, sets, opts, case in runs:
        for solver, name in (("auto", "auto"), ("projected_gradient", "first-order"), ("primal_dual", "primal-dual")):
            rows.append(run(f"{label}, {name}", out, sets, ["-petgran_solver", solver] + opts, case=case))
    # where the interior point fails: the cylinder handed over early, then resumed
    rows.append(run("cylinder, FB 1e-3, -petgran_auto_products 500, auto", out, (), ["-petgran_auto_products", "500"],
                    case="cases/cylinder.toml"))
    return rows


def cohesion(out, quick):
    """Friction with cohesion (μ = 0.5, Bi = 0.1, 0.2, 0.3) at AC 1e-6 by the
    Coulomb form on Meshes 1-3, beside the first-order path (AC 1e-6) and
    Clarabel (AC 1e-4) on Mesh 1."""
    ac = ["-petgran_residual", "alart_curnier"]
    rows = []
    for bi in (0.1, 0.2, 0.3):
        law = [f"rheology.bi={bi}"]
        for mesh in (m for m in MESHES if not (quick and m > 2)):
            rows.append(run(f"mesh {mesh}, Bi {bi}, primal-dual, AC 1e-6", out, [f"mesh.vertices={MESHES[mesh]}"] + law,
                            ["-petgran_solver", "primal_dual", "-petgran_tol", "1e-6"] + ac))
        mesh1 = [f"mesh.vertices={MESHES[1]}"] + law
        rows.append(run(f"mesh 1, Bi {bi}, first-order, AC 1e-6", out, mesh1,
                        FIRST_ORDER + ["-petgran_tol", "1e-6"] + ac))
        rows.append(run(f"mesh 1, Bi {bi}, Clarabel (Alg. 3), AC 1e-4", out, mesh1,
                        ["-petgran_solver", "interior_point", "-petgran_tol", "1e-4"] + ac))
    return rows


def friction(out, quick):
    """The Coulomb form at FB 1e-6 across μ and meshes (P2-P1d: μ 0.1-0.5 on
    Meshes 1-3, where the μ it reaches falls with h); on Mesh 1 across μ
    0.55-1 with Table 2's P2-P1d and with P2-P1 (continuous stress, fewer
    stress components than velocity dofs), beside the Cadoux form (20
    iterations at most) and the first-order path at FB 1e-2; P2-P1 on Mesh 2
    at μ 0.5."""
    cadoux = ["-petgran_solver", "primal_dual", "-petgran_pd_form", "cadoux", "-petgran_tol", "1e-6",
              "-petgran_max_it", "20"]
    rows = []
    for mu in (0.1, 0.25, 0.4, 0.45, 0.5):
        for mesh in (m for m in MESHES if not (quick and m > 2)):
            rows.append(run(f"mesh {mesh}, mu {mu}, P2-P1d, Coulomb form, FB 1e-6", out,
                            [f"mesh.vertices={MESHES[mesh]}", f"rheology.mu={mu}"], COULOMB))
    for mu in (0.55, 0.57, 0.58, 0.6, 0.7, 0.72, 0.75, 0.8, 0.9, 1.0):
        sets = [f"mesh.vertices={MESHES[1]}", f"rheology.mu={mu}"]
        for element in ("P2-P1d", "P2-P1"):
            rows.append(run(f"mesh 1, mu {mu}, {element}, Coulomb form, FB 1e-6", out,
                            sets + [f"discretisation.element={element}"], COULOMB))
        if mu >= 0.6:
            rows.append(run(f"mesh 1, mu {mu}, P2-P1d, Cadoux form, FB 1e-6", out, sets, cadoux))
        rows.append(run(f"mesh 1, mu {mu}, P2-P1d, first-order, FB 1e-2", out, sets,
                        FIRST_ORDER + ["-petgran_tol", "1e-2"]))
    rows.append(run("mesh 2, mu 0.5, P2-P1, Coulomb form, FB 1e-6", out,
                    [f"mesh.vertices={MESHES[2]}", "discretisation.element=P2-P1"], COULOMB))
    return rows


def mesh4(out, quick):
    """Mesh 4: the nearly rigid silo (μ = 1, the Cadoux form), the Bingham
    silo (Bi = 0.95) and μ = 0.1, 0.25 (the Coulomb form) at 1e-6, beside
    the default at FB 1e-2 (μ = 0.5), in one run."""
    sets = [f"mesh.vertices={MESH4}"]
    return [run("mesh 4, default, FB 1e-2", out, sets, ["-petgran_tol", "1e-2"]),
            run("mesh 4, mu 0.1, Coulomb form, FB 1e-6", out, sets + ["rheology.mu=0.1"], COULOMB),
            run("mesh 4, mu 0.25, Coulomb form, FB 1e-6", out, sets + ["rheology.mu=0.25"], COULOMB),
            run("mesh 4, mu 1.0, Cadoux form, FB 1e-6", out, sets + ["rheology.mu=1.0"],
                ["-petgran_solver", "primal_dual", "-petgran_pd_form", "cadoux", "-petgran_tol", "1e-6"]),
            run("mesh 4, Bingham Bi 0.95, primal-dual, AC 1e-6", out, sets + ["rheology.mu=0.0", "rheology.bi=0.95"],
                ["-petgran_solver", "primal_dual", "-petgran_residual", "alart_curnier", "-petgran_tol", "1e-6"])]


def table(rows):
    lines = ["| run | ranks | solver | iterations | factorisations / products / IP iterations | solve (s) | "
             "residual reached | status |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        work = r["factorisations"] if r["solver"] == "primal_dual" else (
            r["interior_point_iterations"] if r["solver"] == "interior_point" else r["delassus_products"])
        before = r.get("handed_over")
        if before:                 # auto: the first-order attempt, then the interior point (or again the first)
            work = f"{before['delassus_products']} products, then " + (
                f"{work - before['delassus_products']} products" if r.get("resumed") else f"{work}")
        residual = f"{r['residual']:.2e}" if r["residual"] is not None else "-"
        seconds = f"{r['solve_seconds']:.2f}" if r["solve_seconds"] is not None else "-"
        status = ("converged" if r["status"] == 0 else "stagnated" if "stagnated" in r["message"] else
                  "steps collapsed" if "(step " in r["message"] else
                  "budget spent" if re.search(r"after \d+ iterations;", r["message"]) else
                  r["message"].split("did not converge: ")[-1])
        work = "-" if work is None else work
        solver = r["solver"] + (" (cadoux)" if "cadoux" in r["options"] or r.get("form") == "cadoux" else "")
        if before:
            solver = ("auto: projected_gradient → primal_dual (failed) → projected_gradient" if r.get("resumed")
                      else f"auto: projected_gradient → {solver}")
        iterations = (f"{before['fixed_point_iterations']}, then {r['iterations']}" if before else r["iterations"])
        lines.append(f"| {r['name']} | {r['ranks']} | {solver} | {iterations} | {work} | {seconds} | "
                     f"{residual} | {status} |")
    return "\n".join(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench/primal_dual")
    parser.add_argument("--quick", action="store_true", help="Meshes 1-2 only")
    parser.add_argument("--part", choices=("all", "solvers", "robustness", "auto", "cohesion", "friction", "mesh4",
                                           "limits"),
                        default="all", help="solvers: primal_dual.md; robustness: robustness.md; auto: auto.md; "
                        "cohesion: cohesion.md; friction: friction.md; mesh4: mesh4.md, limits: limits.md "
                        "(these two not in all)")
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)
    if args.part in ("all", "solvers"):
        write(args.out, "primal_dual", "Primal-dual interior point", solvers(args.out, args.quick))
    if args.part in ("all", "robustness"):
        write(args.out, "robustness", "Issue 17's robustness cases", robustness(args.out, args.quick))
    if args.part in ("all", "auto"):
        write(args.out, "auto", "The default's hand-over", hand_over(args.out, args.quick))
    if args.part in ("all", "cohesion"):
        write(args.out, "cohesion", "Friction with cohesion", cohesion(args.out, args.quick))
    if args.part in ("all", "friction"):
        write(args.out, "friction", "The silo across the friction coefficient", friction(args.out, args.quick))
    if args.part == "mesh4":
        write(args.out, "mesh4", "Mesh 4", mesh4(args.out, args.quick))
    if args.part == "limits":
        rows = limits(args.out, args.quick)
        write(args.out, "limits", "The μ the Coulomb form reaches, by mesh", rows, fitted_limit(rows))


FIRST_ORDER = ["-petgran_solver", "projected_gradient"]
COULOMB = ["-petgran_solver", "primal_dual", "-petgran_pd_form", "coulomb", "-petgran_tol", "1e-6"]


def solvers(out, quick):
    """The Coulomb form against the first-order path and Clarabel by mesh, μ and tolerance."""
    pd = ["-petgran_solver", "primal_dual", "-petgran_pd_form", "coulomb"]
    rows = []
    for mesh, vertices in MESHES.items():
        if quick and mesh > 2:
            break
        sets = [f"mesh.vertices={vertices}"]
        rows.append(run(f"mesh {mesh}, first-order, FB 1e-2", out, sets, FIRST_ORDER + ["-petgran_tol", "1e-2"]))
        rows.append(run(f"mesh {mesh}, primal-dual, FB 1e-6", out, sets, pd + ["-petgran_tol", "1e-6"]))
    if not quick:
        for mu in (0.1, 0.25):
            rows.append(run(f"mesh 3, mu {mu}, primal-dual, FB 1e-6", out,
                            [f"mesh.vertices={MESHES[3]}", f"rheology.mu={mu}"], pd + ["-petgran_tol", "1e-6"]))
    mesh1 = [f"mesh.vertices={MESHES[1]}"]
    rows.append(run("mesh 1, primal-dual, FB 1e-4", out, mesh1, pd + ["-petgran_tol", "1e-4"]))
    rows.append(run("mesh 1, Clarabel (Alg. 3), FB 1e-4", out, mesh1,
                    ["-petgran_solver", "interior_point", "-petgran_tol", "1e-4"]))
    rows.append(run("mesh 1, first-order, FB 1e-4", out, mesh1, FIRST_ORDER + ["-petgran_tol", "1e-4"]))
    hard = {"mu 1": ["rheology.mu=1.0"], "mu 0.9": ["rheology.mu=0.9"], "Re 1000": ["rheology.re=1000.0"],
            "Re 0.001": ["rheology.re=0.001"]}
    for label, sets in hard.items():
        rows.append(run(f"mesh 1, {label}, primal-dual, FB 1e-6", out, mesh1 + sets, pd + ["-petgran_tol", "1e-6"]))
        rows.append(run(f"mesh 1, {label}, first-order, FB 1e-6", out, mesh1 + sets,
                        FIRST_ORDER + ["-petgran_tol", "1e-6"]))
    rows.append(run("mesh 1, primal-dual, FB 1e-6, 2 ranks", out, mesh1, pd + ["-petgran_tol", "1e-6"], ranks=2))
    return rows


def limits(out, quick):
    """The Coulomb form at FB 1e-6 either side of the μ it reaches (LIMITS), Meshes 1-4 (1-2 quick)."""
    return [run(f"mesh {mesh}, mu {mu}, P2-P1d, Coulomb form, FB 1e-6", out,
                [f"mesh.vertices={MESHES.get(mesh, MESH4)}", f"rheology.mu={mu}"], COULOMB)
            for mesh, pair in LIMITS.items() if not (quick and mesh > 2) for mu in pair]


def fitted_limit(rows):
    """μ_limit ∝ h^p by least squares over the bracket midpoints (h ∝ vertices^-1/2), where each mesh's
    lower μ converged and its upper did not; else which bracket failed."""
    midpoints, vertices = [], []
    for below, above in zip(rows[::2], rows[1::2]):
        if below["status"] != 0 or above["status"] == 0:
            return f"No fit: {below['name']} / {above['name']} do not bracket the limit."
        mus = [float(next(a for a in r["sets"] if a.startswith("rheology.mu=")).split("=")[1])
               for r in (below, above)]
        midpoints.append(sum(mus) / 2)
        vertices.append(float(next(a for a in below["sets"] if a.startswith("mesh.vertices=")).split("=")[1]))
    h = [(vertices[0] / v) ** 0.5 for v in vertices]
    p = np.polyfit(np.log(h), np.log(midpoints), 1)[0]
    local = [np.log(m0 / m1) / np.log(h0 / h1) for m0, m1, h0, h1 in zip(midpoints, midpoints[1:], h, h[1:])]
    return (f"Fit over the bracket midpoints {', '.join(f'{m:.4g}' for m in midpoints)} (h ∝ vertices^-1/2): "
            f"μ_limit ∝ h^{p:.2f}; from one mesh to the next {', '.join(f'{q:.2f}' for q in local)}.")


def write(out, name, title, rows, footer=""):
    info = machine()
    with open(os.path.join(out, f"{name}.json"), "w") as f:
        json.dump({"machine": info, "rows": rows}, f, indent=1)
    with open(os.path.join(out, f"{name}.md"), "w") as f:
        f.write(f"# {title} (`python scripts/primal_dual.py --out {out} --part {name.replace('primal_dual', 'solvers')}`)"
                f"\n\nMachine: {info['cpu']}, {info['cores']} cores.  Silo of Table 2 (μ = 0.5, Re = 1, P2-P1d) "
                "unless named; residual = FB (max over points) or AC where named.  Iterations: interior-point "
                "iterations (primal_dual), fixed-point iterations (the others and the Cadoux form).\n\n"
                + table(rows) + "\n" + (f"\n{footer}\n" if footer else ""))
    print(table(rows))
    if footer:
        print(footer)


if __name__ == "__main__":
    main()
