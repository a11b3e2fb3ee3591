"""The inner path and the per-step tolerance of an inertial step (issue 16, item 2).

    python scripts/inertial_step.py --out bench [--outlet 0.5] [--final-time 6] [--window 2]

Runs the silo discharge case (``cases/silo_discharge.toml``, outlet D) from
rest to the final time once per configuration, one after the other on this
machine, and reports over the last ``window`` of time (steady discharge):
Delassus products per step (mean, median, max), seconds per step, and the
mean discharge rate Q̃ with its difference to the tightest tolerance's.
Configurations: the Cadoux loop with APGD (no ADMM), the folded ADMM with
its λ-step through A + Hᵀ(Ξ/σ)H at three penalties σ, and the default path
at the case's tolerance and 5× and 10× tighter.  Writes OUT/inertial_step.md
and OUT/inertial_step.json.
"""
import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile

import numpy as np

CASE = "cases/silo_discharge.toml"
CASE_TOL = 5e-2      # the case's [solver] tol
PATHS = [("Cadoux loop + APGD (no ADMM)", ["-petgran_inner_fold", "0", "-petgran_inner_method", "apgd"], CASE_TOL),
         ("folded ADMM, sigma 0.3", ["-petgran_inner_admm_penalty", "0.3"], CASE_TOL),
         ("folded ADMM, sigma 1.5 (default)", [], CASE_TOL),
         ("folded ADMM, sigma 3", ["-petgran_inner_admm_penalty", "3"], CASE_TOL),
         ("default, tol 1e-2", [], 1e-2),
         ("default, tol 5e-3", [], 5e-3)]


def cpu_name():
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def run(args, options, tol, out):
    command = [sys.executable, "-m", "petgran.cli", "run", CASE, "--out", out, "--quiet",
               "--set", f"mesh.outlet={args.outlet}", "--set", f"time.final_time={args.final_time}",
               "--set", "time.steady_tol=1e-12", "--set", f"solver.tol={tol}",
               *[word for s in args.set for word in ("--set", s)], *options]
    result = subprocess.run(command, capture_output=True, text=True)
    if result.returncode != 0:
        return {"error": (result.stdout + result.stderr).strip().splitlines()[-1]}
    with open(os.path.join(out, "summary.json")) as handle:
        steps = json.load(handle)["steps"]
    t = np.array(steps["time"])
    last = t > t[-1] - args.window + 1e-9
    products = np.array(steps["delassus_products"])[last]
    seconds = np.array(steps["seconds"])[last]
    return {"products_mean": float(products.mean()), "products_median": float(np.median(products)),
            "products_max": int(products.max()), "seconds_per_step": float(seconds.mean()),
            "seconds_median": float(np.median(seconds)), "discharge": float(np.array(steps["discharge"])[last].mean()),
            "steps": int(last.sum())}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out/inertial_step")
    parser.add_argument("--outlet", type=float, default=0.5, help="outlet width D/L (default 0.5)")
    parser.add_argument("--final-time", type=float, default=6.0, help="(default 6: steady from about 5)")
    parser.add_argument("--window", type=float, default=2.0, help="the last window of time measured (default 2)")
    parser.add_argument("--set", action="append", default=[], help="a case override for every run")
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)
    rows = []
    with tempfile.TemporaryDirectory() as work:
        for i, (name, options, tol) in enumerate(PATHS):
            row = {"path": name, "options": options, "tol": tol,
                   **run(args, options, tol, os.path.join(work, f"run{i}"))}
            print(json.dumps(row), flush=True)
            rows.append(row)
    ok = [r for r in rows if "error" not in r]
    reference = min(ok, key=lambda r: r["tol"])["discharge"] if ok else float("nan")
    lines = [f"# Inertial step: inner path and per-step tolerance (silo D = {args.outlet:g})", "",
             f"`python scripts/inertial_step.py --out {args.out} --outlet {args.outlet:g} --final-time "
             f"{args.final_time:g} --window {args.window:g}{''.join(' --set ' + s for s in args.set)}` on {cpu_name()}, {os.cpu_count()} cores, one run "
             f"at a time; each from rest to t = {args.final_time:g}, measured over the last {args.window:g} "
             f"of time (the shipped case discharges steadily from about t = 5).  ΔQ: against the tightest "
             f"tolerance's mean rate.", "",
             "| path | FB tol per step | products per step (mean / median / max) | s per step (mean / median) "
             "| Q̃ (window mean) | ΔQ |", "|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['path']} | {r['tol']:g} | failed: {r['error']} | | | |")
            continue
        lines.append(f"| {r['path']} | {r['tol']:g} | {r['products_mean']:.1f} / {r['products_median']:.0f} / "
                     f"{r['products_max']} | {r['seconds_per_step']:.3f} / {r['seconds_median']:.3f} | "
                     f"{r['discharge']:.4f} | {(r['discharge'] - reference) / reference:+.2%} |")
    with open(os.path.join(args.out, "inertial_step.md"), "w") as handle:
        handle.write("\n".join(lines) + "\n")
    with open(os.path.join(args.out, "inertial_step.json"), "w") as handle:
        json.dump({"outlet": args.outlet, "final_time": args.final_time, "window": args.window,
                   "machine": cpu_name(), "rows": rows}, handle, indent=1)
    print("\n".join(lines))
    return 0 if len(ok) == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
