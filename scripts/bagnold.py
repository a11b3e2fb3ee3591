"""The Bagnold layer on an incline (§6.1.3, Fig. 7): profiles against the closed forms.

    python scripts/bagnold.py --out bench/bagnold [--h 0.0625]

Runs ``cases/bagnold.toml`` (μ = 0.5, a square patch of the layer 0 ≤ y ≤ 1,
no slip on the incline, free surface, σ_ext of the closed form upstream and
downstream) at tan α = 0.9μ (below arctan μ: no flow expected), 1.1μ (the
paper's), 1.3μ and 1.5μ, each with η = |D(u)| (the viscosity fixed point)
and with the constant η = 1/Re (a half-parabola), then η = |D(u)| near
arctan μ (0.95μ, 0.98μ, 1.02μ, 1.05μ: where the solver's noise decides).  Writes OUT/fig7.png (the
velocity and shear-rate profiles along x = 1/2, marks, against the closed
forms, lines: η = |D(u)| on the left pair, η = 1/Re on the right), and
OUT/bagnold.md and .json: per run the L∞ and H¹ velocity errors (relative;
absolute where the closed form does not flow), the viscosity iterations,
the Delassus products and the time.
"""
import argparse
import json
import math
import os
import subprocess
import sys
import time

import numpy as np

from petgran.io.output import machine

CASE = "cases/bagnold.toml"
MU = 0.5
SLOPES = (0.9, 1.1, 1.3, 1.5)               # tan α / μ
NEAR = (0.95, 0.98, 1.02, 1.05)             # either side of arctan μ
LAWS = {"strain_rate": "η = |D(u)|", "constant": "η = 1/Re"}


def gravity(slope):
    alpha = math.atan(slope * MU)
    return [math.sin(alpha), -math.cos(alpha)]


def exact(y, g, law):
    """u_x and du_x/dy of the closed form (Re = 1), as in petgran.fem.reference."""
    s = max(g[0] - MU * -g[1], 0.0)
    depth = 1.0 - y
    if law == "strain_rate":
        return 2.0 / 3.0 * math.sqrt(2 * s) * (1 - depth ** 1.5), math.sqrt(2 * s) * np.sqrt(depth)
    return s * (1 - depth ** 2) / 2, s * depth


def run(out, slope, law, h):
    g = gravity(slope)
    command = [sys.executable, "-m", "petgran.cli", "run", CASE, "--out", out, "--set", f"viscosity.law={law}",
               "--set", f"forcing.gravity=[{g[0]!r}, {g[1]!r}]", "--set", f"mesh.h={h!r}"]
    began = time.perf_counter()
    result = subprocess.run(command, capture_output=True, text=True)
    seconds = time.perf_counter() - began
    message = (result.stdout + result.stderr).strip().splitlines()[-1]
    print(f"tan a = {slope}mu, {law}: {message}", flush=True)
    if result.returncode != 0:
        raise SystemExit(f"bagnold: tan a = {slope} mu, {law} failed: {message}")
    with open(os.path.join(out, "summary.json")) as handle:
        summary = json.load(handle)
    solver = summary["solver"]
    return {"slope": slope, "alpha_deg": math.degrees(math.atan(slope * MU)), "law": law, "gravity": g,
            "errors": summary["errors"], "viscosity_iterations": solver.get("viscosity_iterations", 1),
            "viscosity_stop": solver.get("viscosity_stop", "one solve"),
            "delassus_products": solver["delassus_products"], "stopping_residual": solver["stopping_residual"],
            "seconds": seconds}


def profile(out):
    """(y, u_x) at the vertices on x = 1/2, and (y, du_x/dy) between them (differences)."""
    import meshio
    mesh = meshio.read(os.path.join(out, "fields.xdmf"))
    points, u = mesh.points, mesh.point_data["velocity"][:, 0]
    column = np.abs(points[:, 0] - 0.5) < 1e-9
    order = np.argsort(points[column, 1])
    y, ux = points[column, 1][order], u[column][order]
    return y, ux, 0.5 * (y[1:] + y[:-1]), np.diff(ux) / np.diff(y)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/bagnold_sweep")
    parser.add_argument("--h", type=float, default=0.0625, help="mesh size (the case's: 1/16)")
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)
    rows, profiles = [], {}
    for law in LAWS:
        for slope in SLOPES:
            out = os.path.join(args.out, "runs", f"{law}_{slope}")
            rows.append(run(out, slope, law, args.h))
            profiles[law, slope] = profile(out)
    near = [run(os.path.join(args.out, "runs", f"near_{slope}"), slope, "strain_rate", args.h) for slope in NEAR]
    with open(os.path.join(args.out, "bagnold.json"), "w") as handle:
        json.dump({"mesh_h": args.h, "mu": MU, "runs": rows, "near_arctan_mu": near}, handle, indent=1)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 4, figsize=(14, 4), sharey=True)
    yy = np.linspace(0.0, 1.0, 201)
    for pair, law in zip((axes[:2], axes[2:]), LAWS):
        for slope, colour in zip(SLOPES[1:], ("C0", "C1", "C2")):
            g = gravity(slope)
            y, ux, ym, shear = profiles[law, slope]
            u_exact, shear_exact = exact(yy, g, law)
            label = f"tan α = {slope}μ"
            pair[0].plot(u_exact, yy, colour, lw=1)
            pair[0].plot(ux, y, "o", color=colour, ms=3, label=label)
            pair[1].plot(shear_exact, yy, colour, lw=1)
            pair[1].plot(shear, ym, "o", color=colour, ms=3, label=label)
        pair[0].set_xlabel(f"u_x ({LAWS[law]})")
        pair[1].set_xlabel(f"du_x/dy ({LAWS[law]})")
    axes[0].set_ylabel("y")
    axes[0].legend(fontsize=8)
    fig.suptitle("Bagnold layer, μ = 0.5: numerical (marks, x = 1/2) against the closed forms (lines)")
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "fig7.png"), dpi=110)

    lines = ["# Bagnold layer on an incline (§6.1.3, Fig. 7)", "",
             "Machine: {cpu}, {cores} cores.".format(**machine()), "",
             f"`python scripts/bagnold.py --out {args.out} --h {args.h}` (cases/bagnold.toml: μ = 0.5, "
             f"P2-P1d on the unit square, h = {args.h}, FB < 1e-4 per solve, viscosity fixed point stopped at "
             "a relative velocity change ≤ 1e-4, or after its first solve if that one does not flow).", "",
             "| tan α / μ | α (°) | viscosity | iterations (stop) | L∞ error | H¹ error | products | time (s) |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows + near:
        if r is near[0]:
            lines += ["", "Near arctan μ, η = |D(u)| (no flow expected below 1):", "", *lines[-len(rows) - 2:-len(rows)]]
        e = r["errors"]
        linf = f"{e['linf']:.2e}" if "linf" in e else f"max \\|u\\| = {e['linf_abs']:.1e}"
        h1 = f"{e['h1']:.2e}" if "h1" in e else f"{e['h1_abs']:.1e} (abs.)"
        viscosity = LAWS[r["law"]].replace("|", "\\|")
        lines.append(f"| {r['slope']} | {r['alpha_deg']:.2f} | {viscosity} | {r['viscosity_iterations']} "
                     f"({r['viscosity_stop']}) | {linf} | {h1} | {r['delassus_products']} | {r['seconds']:.1f} |")
    lines += ["", "Time: the whole `petgran run` (start-up, assembly, solves, output).", ""]
    with open(os.path.join(args.out, "bagnold.md"), "w") as handle:
        handle.write("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
