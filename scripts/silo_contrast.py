"""Granular against Newtonian and Bingham discharge (the remark of Fig. 9): only a
pressure-dependent yield stress gives the 3/2 law.

    python scripts/silo_contrast.py --out bench/silo/contrast SWEEP_DIR [SWEEP_DIR ...]

Reads the silo_sweep.json of each sweep (``scripts/silo_sweep.py``, e.g.
``--mu 0.5``, ``--mu 0``, ``--mu 0 --bi 0.1``), and writes OUT/contrast.md
(each sweep's free-exponent fit Q̃ = C (D̃ − k d̃_p)^n and the misfit of the
3/2 law) and OUT/contrast.png (Q̃ against D̃ on log–log axes, with the fits).
"""
import argparse
import json
import os
import sys

import numpy as np

GRAIN = 1 / 11.2


def label(sweep):
    words = sweep["command"]
    value = {name: words[words.index(name) + 1] for name in ("--mu", "--bi", "--re") if name in words}
    if "--mu-i" in words:
        return "mu(I)"
    mu, bi = float(value.get("--mu", 0.5)), float(value.get("--bi", 0))
    kind = "granular" if mu > 0 else ("Bingham" if bi > 0 else "Newtonian")
    return f"{kind} (mu {mu:g}, Bi {bi:g}, Re {float(value.get('--re', 100)):g})"


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sweeps", nargs="+", help="output directories of scripts/silo_sweep.py")
    parser.add_argument("--out", default="out/silo_contrast")
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 4.5))
    lines = ["# Silo discharge: granular against Newtonian and Bingham", "",
             f"`python scripts/silo_contrast.py --out {args.out} {' '.join(args.sweeps)}`; fits of "
             "Q̃ = C (D̃ − k d̃_p)^n (k in grain diameters, L = 11.2 d_p) with n free, and the RMS relative "
             "misfit of the best n = 3/2 fit.", "",
             "| rheology | outlets D̃ | C | k | free exponent n | misfit, n free | misfit, n = 3/2 |",
             "|---|---|---|---|---|---|---|"]
    for directory in args.sweeps:
        with open(os.path.join(directory, "silo_sweep.json")) as handle:
            sweep = json.load(handle)
        outlets = np.array([r["outlet"] for r in sweep["rows"]])
        rates = np.array([r["discharge"] for r in sweep["rows"]])
        free, fit = sweep["free_fit"], sweep["fit"]
        name = label(sweep)
        lines.append(f"| {name} | {' '.join(f'{d:g}' for d in outlets)} | {free['C']:.3f} | {free['k']:.2f} | "
                     f"{free['exponent']:.3f} | {free['misfit']:.2%} | {fit['misfit']:.2%} |")
        points = ax.loglog(outlets, rates, "o", label=f"{name}: n = {free['exponent']:.2f}")[0]
        d = np.linspace(outlets.min() * 0.95, outlets.max() * 1.05, 100)
        ax.loglog(d, free["C"] * np.maximum(d - free["k"] * GRAIN, 1e-12) ** free["exponent"], "-",
                  color=points.get_color(), lw=0.8)
    ax.set(xlabel="outlet D / L", ylabel="Q / (g^1/2 L^3/2)", title="Silo discharge: free-exponent fits")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "contrast.png"), dpi=120)
    with open(os.path.join(args.out, "contrast.md"), "w") as handle:
        handle.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
