"""The silo discharge batch (§6.2.1, Table 1, Fig. 9): Q̃ against the outlet D.

    python scripts/silo_sweep.py --out out/silo [--outlets 0.5 0.75 1 1.25 1.5 2] [--mu 0.5] [--re 100]
                                 [--bi 0] [--mu-i] [--jobs 2] [--quick] [--set key=value ...]

Each outlet is one ``petgran run cases/silo_discharge.toml`` process (``--jobs``
at a time) into OUT/D<value>; a rerun skips the runs that finished and
continues interrupted ones from their checkpoint (``--restart``).  Then fits
Q̃ = C (D̃ − k d̃_p)^{3/2} (k in grain diameters, d̃_p = 1/11.2: L = 11.2 d_p as
in Table 1) by linear least squares on Q̃^{2/3}, and Q̃ = C (D̃ − k d̃_p)^n with
a free exponent n, and writes OUT/silo_sweep.md (the fit, a table in Table 1's
layout with the paper's values), OUT/silo_sweep.json and OUT/fig9.png.
``--mu-i`` runs the μ(I) silo of §6.2.2 (μ_s = 0.32, Δμ = 0.28, I₀ = 0.4):
OUT/fig10.png, and OUT/fig11.png, the velocity profiles of the D̃ = 1 run.
"""
import argparse
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

GRAIN = 1 / 11.2                     # d_p / L (Table 1)
CASE = "cases/silo_discharge.toml"
# Table 1 (Re, Bi) columns, C and k per mu; the mu(I) silo of Sec. 6.2.2 with Staron et al. 2014
PAPER = {(100.0, 0.0): {0.3: (1.70, 0.0), 0.4: (1.54, 0.87), 0.5: (1.35, 0.83)},
         (100.0, 0.1): {0.3: (1.44, 0.96), 0.4: (1.52, 2.49), 0.5: (1.43, 3.2)},
         (1000.0, 0.0): {0.3: (1.77, 0.0), 0.4: (1.54, 0.38), 0.5: (1.35, 0.22)},
         (10.0, 0.0): {0.3: (2.00, 3.34), 0.4: (1.48, 3.07), 0.5: (1.33, 3.56)}}
PAPER_MU_I = {"paper": (1.48, 0.52), "Staron et al. 2014": (1.48, 0.73)}
MU_I = {"mu_i.mu_s": 0.32, "mu_i.delta_mu": 0.28, "mu_i.i0": 0.4, "mu_i.grain": GRAIN}
QUICK = ["mesh.h_max=1.0", "time.final_time=1.0", "time.dt=0.05"]


def run_one(args, outlet):
    """One outlet's run (skipped if it finished with the same settings, continued
    if interrupted); its summary or None."""
    out = os.path.join(args.out, f"D{outlet:g}")
    summary = os.path.join(out, "summary.json")
    sets = [f"mesh.outlet={outlet}", f"rheology.mu={args.mu}", f"rheology.re={args.re}", f"rheology.bi={args.bi}",
            *([f"{k}={v}" for k, v in MU_I.items()] if args.mu_i else []), *(QUICK if args.quick else []),
            # mu = 0 (Newtonian, Bingham): no FB residual, the case's tolerance on Alart-Curnier's
            *(["solver.residual=alart_curnier"] if args.mu == 0 and not args.mu_i else []), *args.set]
    if os.path.exists(summary):
        with open(summary) as handle:
            done = json.load(handle)
        words = done.get("command_line", [])
        same = [w for previous, w in zip(words, words[1:]) if previous == "--set"] == sets
        if done.get("solver", {}).get("converged") and same:       # finished, with these settings
            return done
    work = os.path.join(args.out, f".D{outlet:g}.petgran-work")
    command = [sys.executable, "-m", "petgran.cli", "run", CASE, "--out", out, "--quiet",
               *[word for s in sets for word in ("--set", s)]]
    result = None
    if os.path.exists(os.path.join(work, "checkpoint.npz")):
        result = subprocess.run([*command, "--restart"], capture_output=True, text=True)
    if result is None or result.returncode == 2:          # no checkpoint, or one of other settings
        result = subprocess.run(command, capture_output=True, text=True)
    print(f"D = {outlet:g}: {(result.stdout + result.stderr).strip().splitlines()[-1]}", flush=True)
    if result.returncode != 0 or not os.path.exists(summary):
        return None
    with open(summary) as handle:
        return json.load(handle)


def beverloo_fit(outlets, rates):
    """Q = C (D − k d)^{3/2}: linear least squares on Q^{2/3} = C^{2/3} D − C^{2/3} k d."""
    slope, intercept = np.polyfit(outlets, np.asarray(rates) ** (2 / 3), 1)
    return slope ** 1.5, -intercept / (slope * GRAIN)


def free_exponent_fit(outlets, rates, start):
    """Q = C (D − k d)^n by nonlinear least squares on the relative misfit, from the 3/2 fit."""
    from scipy.optimize import curve_fit

    def law(d, c, k, n):
        return c * np.maximum(d - k * GRAIN, 1e-12) ** n
    (c, k, n), _ = curve_fit(law, outlets, rates, p0=(*start, 1.5), sigma=rates, maxfev=20000)
    return c, k, n


def misfit(outlets, rates, c, k, n=1.5):
    """The fit's RMS relative misfit over the outlets."""
    model = c * np.maximum(np.asarray(outlets) - k * GRAIN, 0.0) ** n
    return float(np.sqrt(np.mean((model / np.asarray(rates) - 1.0) ** 2)))


def write(args, rows, seconds):
    outlets = [r["outlet"] for r in rows]
    rates = [r["discharge"] for r in rows]
    c, k = beverloo_fit(outlets, rates)
    c_n, k_n, n = free_exponent_fit(outlets, rates, (c, k)) if len(rows) >= 4 else (np.nan, np.nan, np.nan)
    misfits = misfit(outlets, rates, c, k), misfit(outlets, rates, c_n, k_n, n) if np.isfinite(n) else np.nan
    rheology = "mu(I) (mu_s 0.32, delta_mu 0.28, I0 0.4)" if args.mu_i else f"mu = {args.mu:g}"
    cell = PAPER.get((args.re, args.bi), {}).get(args.mu)              # Table 1 has no such cell: no row
    paper = PAPER_MU_I if args.mu_i else ({"paper": cell} if cell else {})
    from petgran.io.output import machine
    info = machine()
    lines = [f"# Silo discharge sweep: {rheology}, Re = {args.re:g}, Bi = {args.bi:g}", "",
             f"`{' '.join(sys.argv)}`; {len(rows)} outlets, {seconds:.0f} s in all ({args.jobs} at a time; the "
             f"runs' own times sum to {sum(r['seconds'] for r in rows):.0f} s, a rerun reuses finished runs) on "
             f"{info['cpu']}, {info['cores']} cores.  Q̃: the whole silo's dimensionless discharge rate "
             "(twice the half-silo's flux through the outlet), at steady discharge or the final time.", "",
             "| D̃ | Q̃ | ended | t | steps | products per step (mean / max, last window) | s per step | vertices |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        cost = r["cost"]
        lines.append(f"| {r['outlet']:g} | {r['discharge']:.4f} | {r['ended']} | {r['time']:.2f} | {r['steps']} | "
                     f"{cost['mean_delassus_products']:.1f} / {cost['max_delassus_products']} | "
                     f"{cost['mean_seconds']:.3f} | {r['vertices']} |")
    lines += ["", "Beverloo fits, k in grain diameters (L = 11.2 d_p), beside the paper's (Table 1 layout):", "",
              "| | C | k | exponent | RMS relative misfit |", "|---|---|---|---|---|",
              f"| petgran, exponent 3/2 | {c:.3f} | {k:.2f} | 1.5 | {misfits[0]:.2%} |",
              f"| petgran, free exponent | {c_n:.3f} | {k_n:.2f} | {n:.3f} | {misfits[1]:.2%} |" if np.isfinite(n) else
              f"| petgran, free exponent | — | — | — | (three parameters: needs 4 outlets, {len(rows)} run) |"]
    lines += [f"| {name} | {pc:.2f} | {pk:.2f} | 1.5 | |" for name, (pc, pk) in paper.items()]
    fits = lines[-4 - len(paper):]
    plot(args, outlets, rates, (c, k), (c_n, k_n, n), rheology)
    if args.mu_i and 1.0 in outlets:
        lines += ["", "Velocity profiles of the D̃ = 1 run (D = 11.2 d_p, Staron et al. 2014's silo): "
                  "[fig11.png](fig11.png)", "", profiles(os.path.join(args.out, "D1"), os.path.join(args.out, "fig11.png"))]
    with open(os.path.join(args.out, "silo_sweep.md"), "w") as handle:
        handle.write("\n".join(lines) + "\n")
    with open(os.path.join(args.out, "silo_sweep.json"), "w") as handle:
        json.dump({"command": sys.argv, "machine": info, "seconds": seconds, "rows": rows,
                   "fit": {"C": c, "k": k, "misfit": misfits[0]},
                   "free_fit": {"C": c_n, "k": k_n, "exponent": n, "misfit": misfits[1]},
                   "paper": paper}, handle, indent=2)
    print("\n".join(fits))


def profiles(run, path):
    """Fig. 11: the velocity of a run along the silo's axis (x = 0: −u_y
    against height) and across the outlet (y = 0: −u_y against x, the whole
    outlet by symmetry), interpolated linearly from the written vertex
    velocities; a line on their maxima."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import meshio
    from matplotlib.tri import LinearTriInterpolator, Triangulation
    mesh = meshio.read(os.path.join(run, "fields.xdmf"))
    x, y = mesh.points[:, 0], mesh.points[:, 1]
    tri = Triangulation(x, y, mesh.cells_dict["triangle"])
    down = LinearTriInterpolator(tri, -mesh.point_data["velocity"][:, 1])
    heights = np.linspace(y.min(), y.max(), 200)
    with open(os.path.join(run, "summary.json")) as handle:
        half = 0.5 * float(json.load(handle)["case"]["mesh"]["outlet"])
    across = np.linspace(-half, half, 101)
    axis_speed = np.ma.filled(down(np.zeros_like(heights), heights), np.nan)
    outlet_speed = np.ma.filled(down(np.abs(across), np.zeros_like(across)), np.nan)
    fig, (left, right) = plt.subplots(1, 2, figsize=(9, 3.8))
    left.plot(heights, axis_speed)
    left.set(xlabel="height y / L (x = 0, the axis)", ylabel="-u_y", title="vertical section")
    right.plot(across, outlet_speed)
    right.set(xlabel="x / L (y = 0, the outlet)", ylabel="-u_y", title="horizontal section")
    for ax in (left, right):
        ax.grid(alpha=0.3)
    fig.suptitle("Fig. 11: mu(I) silo, D = 11.2 d_p, velocity profiles")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return (f"The largest downward speed on the axis is {np.nanmax(axis_speed):.3f} at y = "
            f"{heights[np.nanargmax(axis_speed)]:.2f}; at the outlet's centre it is {outlet_speed[50]:.3f}.")


def plot(args, outlets, rates, fit, free, rheology):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    d = np.linspace(min(outlets) * 0.9, max(outlets) * 1.05, 100)
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    ax.plot(outlets, rates, "o", label="petgran")
    ax.plot(d, fit[0] * np.maximum(d - fit[1] * GRAIN, 0) ** 1.5, "-",
            label=f"C (D - k d_p)^(3/2): C = {fit[0]:.2f}, k = {fit[1]:.2f}")
    if np.isfinite(free[2]):
        ax.plot(d, free[0] * np.maximum(d - free[1] * GRAIN, 0) ** free[2], "--", label=f"free exponent {free[2]:.2f}")
    figure = "fig10" if args.mu_i else "fig9"
    ax.set(xlabel="outlet D / L", ylabel="discharge rate Q / (g^1/2 L^3/2)",
           title=f"Fig. {figure[3:]}: {rheology},\nRe = {args.re:g}, Bi = {args.bi:g}")
    ax.title.set_fontsize(10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, figure + ".png"), dpi=120)
    plt.close(fig)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out/silo")
    parser.add_argument("--outlets", type=float, nargs="+", help="outlet widths D/L (default 0.5 0.75 1 1.25 "
                        "1.5 2; --quick: 1 1.5 2)")
    parser.add_argument("--mu", type=float, default=0.5)
    parser.add_argument("--re", type=float, default=100.0)
    parser.add_argument("--bi", type=float, default=0.0)
    parser.add_argument("--mu-i", action="store_true", help="the mu(I) rheology of Sec. 6.2.2")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="coarse mesh, one time unit (tests)")
    parser.add_argument("--set", action="append", default=[], help="a case override for every run")
    args = parser.parse_args()
    args.outlets = args.outlets or ([1.0, 1.5, 2.0] if args.quick else [0.5, 0.75, 1.0, 1.25, 1.5, 2.0])
    if len(args.outlets) < 3:
        parser.error("the fit needs at least 3 outlets")
    os.makedirs(args.out, exist_ok=True)
    start = time.perf_counter()
    with ThreadPoolExecutor(args.jobs) as pool:
        summaries = list(pool.map(lambda d: run_one(args, d), args.outlets))
    failed = [d for d, s in zip(args.outlets, summaries) if s is None]
    if failed:
        raise SystemExit(f"silo_sweep: the runs of D = {', '.join(f'{d:g}' for d in failed)} failed "
                         "(their lines above say why); rerun to continue them")
    rows = [{"outlet": d, "discharge": s["time"]["discharge"], "ended": s["time"]["ended"], "time": s["time"]["time"],
             "steps": s["time"]["steps"], "cost": s["time"]["cost_at_the_end"], "vertices": s["mesh"]["vertices"],
             "seconds": sum(s["timings"].values())}
            for d, s in zip(args.outlets, summaries)]
    write(args, rows, time.perf_counter() - start)


if __name__ == "__main__":
    main()
