"""Granular flow past a cylinder (§6.3): drag against Froude number (Fig. 13) and the fields (Fig. 14).

    python scripts/cylinder.py --out bench/cylinder [--jobs 2]

Runs ``cases/cylinder.toml`` (a channel of width L = 1 and length 4, gravity
along it, no slip on the walls and the cylinder, the inlet traction-free,
p_ext on the outlet; μ = 0.5, Re = 100, Bi = 0, creeping) for the cylinder
diameters D̃ = D/L in DIAMETERS and the outlet pressures in PRESSURES, all
with h_min = D/80 on the cylinder, and once more at p_ext = JAMMED with
the interior point (a jammed channel: the dual solver's velocity is not to
be trusted there, see bench/cylinder/cylinder.md).  Per run: U∞ = −(inlet flux)/L, the
drag F_D (the x-force of the grains on the cylinder, from the discrete
momentum balance, and from the recovered stress on the cylinder: their gap
is reported), Fr = U∞/√D̃ and C_D = F_D/(½U∞²D̃).  Fits log C_D against
log Fr per diameter (the slope; −2 is a rate-independent drag) and reports
F_D/D̃ (C_D against U∞ is the same for every D̃ if F_D ∝ D̃).  Then Fig. 14's fields: L = 4D (D̃ = 1/4), μ = 0.3, p_ext = 0: the
speed, the pressure and |τ|, and the wake behind the cylinder where the
pressure is zero.  Writes OUT/fig13.png, OUT/fig14.png, OUT/cylinder.md
and .json.
"""
import argparse
import concurrent.futures
import json
import os
import subprocess
import sys
import time

import numpy as np

from petgran.io.output import machine

CASE = "cases/cylinder.toml"
DIAMETERS = (0.125, 0.1875, 0.25)
PRESSURES = (0.0, 0.1, 0.2, 0.3)
H_MIN = 1 / 80            # x D̃ on the cylinder: the drag from the recovered stress within 1 % of the balance's (4 % at D̃/20)
JAMMED = 0.6              # an outlet pressure that holds the grains (D̃ = 1/4 jams between 0.4 and 0.45)
FIELDS = {"diameter": 0.25, "mu": 0.3, "pressure": 0.0}


def run(out, diameter, pressure, mu=0.5, options=()):
    command = [sys.executable, "-m", "petgran.cli", "run", CASE, "--out", out, "--set", f"mesh.diameter={diameter}",
               "--set", f"mesh.h_min={H_MIN * diameter!r}", "--set", f"boundary.outlet.pressure={pressure}",
               "--set", f"rheology.mu={mu}", *options]
    summary = _finished(out, command)
    reused = summary is not None
    if not reused:
        result = subprocess.run(command, capture_output=True, text=True)
        message = (result.stdout + result.stderr).strip().splitlines()[-1]
        print(f"D = {diameter}, p_ext = {pressure}, mu = {mu}: {message}", flush=True)
        if result.returncode != 0:
            raise SystemExit(f"cylinder: D = {diameter}, p_ext = {pressure} failed: {message}")
        summary = _finished(out, command)
    seconds = sum(summary["timings"][phase] for phase in ("assembly", "setup", "solve"))
    u = -summary["fluxes"]["inlet"] / 1.0                      # channel width L = 1
    drag = summary["forces"]["cylinder"]["from_balance"][0]
    stress = summary["forces"]["cylinder"]["from_stress"][0]
    return {"diameter": diameter, "pressure": pressure, "mu": mu, "U": u, "drag": drag, "drag_from_stress": stress,
            "drag_gap": abs(stress - drag) / abs(drag), "Fr": u / np.sqrt(diameter),
            "C_D": drag / (0.5 * u * u * diameter) if u > 0 else None,
            "vertices": summary["mesh"]["vertices"], "delassus_products": summary["solver"]["delassus_products"],
            "stopping_residual": summary["solver"]["stopping_residual"], "seconds": seconds, "reused": reused}


def _finished(out, command):
    """The summary of a run of ``command`` that finished in ``out``, or None
    (a rerun of the script re-plots without solving again)."""
    try:
        with open(os.path.join(out, "summary.json")) as handle:
            summary = json.load(handle)
    except FileNotFoundError:
        return None
    def settings(words):                           # the command's words after "run", without --out DIR
        i = words.index("--out") if "--out" in words else len(words)
        return words[:i] + words[i + 2:]
    same = settings(summary.get("command_line", [])[1:]) == settings(command[3:])
    return summary if same and summary.get("solver", {}).get("converged") else None


def wake(out, diameter, tol):
    """The zero-pressure zone behind the cylinder: cells downstream of it, within
    the cylinder's shadow |y| < D/2, with p ≤ tol·max p; its x-extent and max p."""
    import meshio
    mesh = meshio.read(os.path.join(out, "fields.xdmf"))
    cells = mesh.cells_dict["triangle"]
    centre = mesh.points[cells].mean(axis=1)
    p = mesh.cell_data["pressure"][0]
    behind = (centre[:, 0] > 2.0 + diameter / 2) & (np.abs(centre[:, 1]) < diameter / 2)
    zero = behind & (p <= tol * p.max())
    # the zone: the zero-pressure cells of the shadow from the cylinder's back up to the first pressurised one
    xs = np.sort(centre[behind, 0])
    pressurised = np.sort(centre[behind & ~zero, 0])
    end = pressurised[0] if len(pressurised) else xs[-1]
    zone = zero & (centre[:, 0] < end)
    return {"x_from": 2.0 + diameter / 2, "x_to": float(end), "cells": int(zone.sum()),
            "max_pressure_in_zone": float(p[zone].max()) if zone.any() else None, "max_pressure": float(p.max())}, mesh


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/cylinder_sweep")
    parser.add_argument("--jobs", type=int, default=2, help="runs at a time (each on one core)")
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)
    began = time.perf_counter()
    cells = [(d, p) for d in DIAMETERS for p in PRESSURES]
    with concurrent.futures.ThreadPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(lambda c: run(os.path.join(args.out, "runs", f"D{c[0]}_p{c[1]}"), *c), cells))
        jammed = list(pool.map(lambda d: run(os.path.join(args.out, "runs", f"D{d}_jammed"), d, JAMMED,
                                             options=("-petgran_solver", "interior_point", "-petgran_tol", "1e-6")),
                               DIAMETERS))
        fields_out = os.path.join(args.out, "runs", "fields")
        field_row = run(fields_out, FIELDS["diameter"], FIELDS["pressure"], FIELDS["mu"])
    fits = {}
    for d in DIAMETERS:
        mine = [r for r in rows if r["diameter"] == d and r["C_D"]]
        slope, _ = np.polyfit(np.log([r["Fr"] for r in mine]), np.log([r["C_D"] for r in mine]), 1)
        fits[d] = {"slope": float(slope), "drag_over_D": [r["drag"] / d for r in mine]}
    zone, mesh = wake(fields_out, FIELDS["diameter"], 1e-3)
    total = time.perf_counter() - began
    with open(os.path.join(args.out, "cylinder.json"), "w") as handle:
        json.dump({"runs": rows, "jammed": jammed, "fits": {str(k): v for k, v in fits.items()}, "fields": field_row, "wake": zone,
                   "seconds": total}, handle, indent=1)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for d, colour in zip(DIAMETERS, ("C0", "C1", "C2")):
        mine = [r for r in rows if r["diameter"] == d and r["C_D"]]
        fr, u, cd = (np.array([r[k] for r in mine]) for k in ("Fr", "U", "C_D"))
        label = f"D̃ = {d:g} (slope {fits[d]['slope']:.2f})"
        axes[0].loglog(fr, cd, "o-", color=colour, label=label)
        axes[1].loglog(u, cd, "o-", color=colour, label=f"D̃ = {d:g}")
    axes[0].set_xlabel("Fr = U∞/√D̃")
    axes[0].set_ylabel("C_D = F_D / (½ U∞² D̃)")
    axes[1].set_xlabel("U∞")
    axes[1].set_ylabel("C_D")
    for ax in axes:
        ax.legend(fontsize=8)
        ax.grid(True, which="both", alpha=0.3)
        for axis in (ax.xaxis, ax.yaxis):        # within a decade or two: ticks at 1, 2, 5 of each
            axis.set_major_locator(matplotlib.ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
            axis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
            axis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    fig.suptitle("Drag on a cylinder, μ = 0.5, Re = 100 (p_ext " + ", ".join(f"{p:g}" for p in PRESSURES) + ")")
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "fig13.png"), dpi=110)

    import matplotlib.tri as mtri
    tri = mtri.Triangulation(mesh.points[:, 0], mesh.points[:, 1], mesh.cells_dict["triangle"])
    speed = np.linalg.norm(mesh.point_data["velocity"][:, :2], axis=1)
    stress = mesh.cell_data["stress"][0][:, :2, :2]
    deviator = stress - 0.5 * np.trace(stress, axis1=1, axis2=2)[:, None, None] * np.eye(2)
    tau = np.sqrt(0.5 * np.einsum("cij,cij->c", deviator, deviator))
    fig, axes = plt.subplots(3, 1, figsize=(10, 8))
    for ax, (title, values) in zip(axes, [("speed |u|", speed), ("pressure p", mesh.cell_data["pressure"][0]),
                                          ("|τ|", tau)]):
        shown = ax.tripcolor(tri, values, shading="gouraud" if values is speed else "flat", cmap="viridis")
        if values is not speed:
            ax.tricontour(tri, speed, levels=8, colors="w", linewidths=0.4)
        fig.colorbar(shown, ax=ax)
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=9)
    axes[1].plot([zone["x_from"], zone["x_to"]], [0, 0], "r-", lw=2, label="p = 0 wake")
    axes[1].legend(fontsize=8, loc="upper right")
    fig.suptitle(f"Flow past a cylinder, L = 4D, μ = {FIELDS['mu']}, Re = 100, p_ext = {FIELDS['pressure']:g}")
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "fig14.png"), dpi=110)

    everything = rows + jammed + [field_row]
    reused = sum(r["reused"] for r in everything)
    lines = ["# Flow past a cylinder (§6.3, Fig. 13–14)", "",
             "Machine: {cpu}, {cores} cores.".format(**machine()), "",
             f"`python scripts/cylinder.py --out {args.out}` (cases/cylinder.toml, h_min = D/80 on the cylinder, "
             f"FB < 1e-3; {total:.0f} s in all, {args.jobs} runs at a time"
             + (f", {reused} of {len(everything)} runs from an earlier invocation" if reused else "")
             + "; solve: a run's assembly, set-up and solve, from its summary).", "",
             "| D̃ | p_ext | U∞ | F_D | F_D (recovered stress) | gap | Fr | C_D | products | solve (s) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        cd = f"{r['C_D']:.3g}" if r["C_D"] else "no flow"
        lines.append(f"| {r['diameter']:g} | {r['pressure']:g} | {r['U']:.4g} | {r['drag']:.4f} | "
                     f"{r['drag_from_stress']:.4f} | {r['drag_gap']:.2%} | {r['Fr']:.3g} | {cd} | "
                     f"{r['delassus_products']} | {r['seconds']:.1f} |")
    lines += ["", f"Jammed (p_ext = {JAMMED}, interior point, FB < 1e-6):", "",
              "| D̃ | U∞ | F_D (static) | F_D (recovered stress) | solve (s) |", "|---|---|---|---|---|"]
    for r in jammed:
        lines.append(f"| {r['diameter']:g} | {r['U']:.1e} | {r['drag']:.4f} | {r['drag_from_stress']:.4f} | "
                     f"{r['seconds']:.1f} |")
    lines += ["", "Fitted slopes of log C_D against log Fr, and F_D/D̃ over the sweep:", ""]
    for d, fit in fits.items():
        lines.append(f"- D̃ = {d:g}: slope {fit['slope']:.3f}; F_D/D̃ from {min(fit['drag_over_D']):.3f} "
                     f"to {max(fit['drag_over_D']):.3f}")
    lines += ["", f"Fields (fig14.png): D̃ = {FIELDS['diameter']}, μ = {FIELDS['mu']}, p_ext = {FIELDS['pressure']}: "
              f"U∞ = {field_row['U']:.3f}, F_D = {field_row['drag']:.4f}.  The wake: behind the cylinder "
              f"(|y| < D/2), x from {zone['x_from']:.3f} to {zone['x_to']:.3f}, {zone['cells']} cells with "
              f"p ≤ 1e-3 max p; the largest pressure there is "
              + (f"{zone['max_pressure_in_zone']:.2e}" if zone["cells"] else "-")
              + f" (max p in the channel {zone['max_pressure']:.3f}).", ""]
    with open(os.path.join(args.out, "cylinder.md"), "w") as handle:
        handle.write("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
