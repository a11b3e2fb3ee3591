"""Velocity and stress fields of a discharging silo, creeping against inertial (App. B, Fig. 16–18).

    python scripts/silo_fields.py --out bench/silo/fields [--outlet 2] [--mu 0.3] [--re 100]

Runs ``cases/silo_discharge.toml`` (the half-silo of Fig. 8, extended 0.5
below the outlet as in App. B) twice on the same mesh: inertial (§5) until the
discharge is steady, and creeping (§4: the same case without its [time]
table, solved to the creeping default FB < 1e-2).  Writes
OUT/fig16_velocity.png (the axial velocity, read as the component along
the silo's axis, u_y here, and the horizontal u_x), OUT/fig17_pressure.png, OUT/fig18_deviatoric.png (the
normal τ_xx and tangential τ_xy components of the deviatoric stress
τ = σ − (tr σ / 2) I of the written stress σ), and OUT/fields.md with the
extremes of each field.
"""
import argparse
import os
import subprocess
import sys
import tomllib

import numpy as np

CASE = "cases/silo_discharge.toml"


def toml_text(table, prefix=""):
    """A case (nested dicts of numbers, strings, lists) as TOML text."""
    def value(v):
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(v)
    lines = [f"{key} = {value(v)}" for key, v in table.items() if not isinstance(v, dict)]
    for key, v in table.items():
        if isinstance(v, dict):
            lines += ["", f"[{prefix}{key}]", toml_text(v, f"{prefix}{key}.")]
    return "\n".join(lines)


def run(case_file, out, sets):
    command = [sys.executable, "-m", "petgran.cli", "run", case_file, "--out", out, "--quiet",
               *[word for s in sets for word in ("--set", s)]]
    result = subprocess.run(command, capture_output=True, text=True)
    message = (result.stdout + result.stderr).strip().splitlines()[-1]
    print(message, flush=True)
    if result.returncode != 0:
        raise SystemExit(f"silo_fields: {case_file} failed: {message}")


def fields(out):
    import meshio
    mesh = meshio.read(os.path.join(out, "fields.xdmf"))
    stress = mesh.cell_data["stress"][0][:, :2, :2]
    deviator = stress - 0.5 * np.trace(stress, axis1=1, axis2=2)[:, None, None] * np.eye(2)
    return {"points": mesh.points[:, :2], "triangles": mesh.cells_dict["triangle"],
            "u_x": mesh.point_data["velocity"][:, 0], "u_y": mesh.point_data["velocity"][:, 1],
            "pressure": mesh.cell_data["pressure"][0],
            "tau_xx": deviator[:, 0, 0], "tau_xy": deviator[:, 0, 1]}


def plot(runs, names, path, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.tri import Triangulation
    fig, axes = plt.subplots(len(names), 2, figsize=(9, 4.2 * len(names)), squeeze=False)
    for row, name in enumerate(names):
        for col, label in enumerate(("creeping", "inertial")):
            f = runs[label]
            tri = Triangulation(f["points"][:, 0], f["points"][:, 1], f["triangles"])
            ax = axes[row, col]
            values = f[name]
            shading = "gouraud" if len(values) == len(f["points"]) else "flat"
            image = ax.tripcolor(tri, values, shading=shading, cmap="viridis")
            fig.colorbar(image, ax=ax, shrink=0.8)
            ax.set_aspect("equal")
            ax.set_title(f"{name}, {label}")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out/silo_fields")
    parser.add_argument("--outlet", type=float, default=2.0, help="outlet width D/L (default 2)")
    parser.add_argument("--mu", type=float, default=0.3)
    parser.add_argument("--re", type=float, default=100.0)
    args = parser.parse_args()
    os.makedirs(args.out, exist_ok=True)
    # App. B: "the geometry described in Figure 8 was slightly extended below the outlet"
    sets = [f"mesh.outlet={args.outlet}", "mesh.extension=0.5", f"rheology.mu={args.mu}", f"rheology.re={args.re}",
            "rheology.bi=0"]
    run(CASE, os.path.join(args.out, "inertial"), sets)
    with open(CASE, "rb") as handle:
        case = tomllib.load(handle)
    del case["time"]
    case["title"] = "Creeping silo (App. B): " + CASE + " without [time]"
    case["solver"] = {"residual": "fischer_burmeister", "tol": 1e-2}
    creeping_case = os.path.join(args.out, "creeping.toml")
    with open(creeping_case, "w") as handle:
        handle.write(toml_text(case) + "\n")
    run(creeping_case, os.path.join(args.out, "creeping"), sets)

    runs = {label: fields(os.path.join(args.out, label)) for label in ("creeping", "inertial")}
    title = f"silo D = {args.outlet:g}, Re = {args.re:g}, mu = {args.mu:g}, Bi = 0"
    plot(runs, ["u_y", "u_x"], os.path.join(args.out, "fig16_velocity.png"),
         "Axial (vertical) and horizontal velocity (Fig. 16), " + title)
    plot(runs, ["pressure"], os.path.join(args.out, "fig17_pressure.png"), "Pressure (Fig. 17), " + title)
    plot(runs, ["tau_xx", "tau_xy"], os.path.join(args.out, "fig18_deviatoric.png"),
         "Deviatoric stress (Fig. 18), " + title)
    lines = [f"# Silo fields, creeping against inertial ({title})", "",
             f"`python scripts/silo_fields.py --out {args.out} --outlet {args.outlet:g} --mu {args.mu:g} "
             f"--re {args.re:g}`: fig16_velocity.png, fig17_pressure.png, fig18_deviatoric.png.", "",
             "| field | creeping min / max | inertial min / max |", "|---|---|---|"]
    for name in ("u_y", "u_x", "pressure", "tau_xx", "tau_xy"):
        c, i = runs["creeping"][name], runs["inertial"][name]
        lines.append(f"| {name} | {c.min():.3g} / {c.max():.3g} | {i.min():.3g} / {i.max():.3g} |")
    # where the pressure peaks: at the outlet's edge (creeping) or spread over the floor (inertial)
    for label in ("creeping", "inertial"):
        f = runs[label]
        centroid = f["points"][f["triangles"][np.argmax(f["pressure"])]].mean(axis=0)
        lines.append(f"\n{label}: the highest pressure {f['pressure'].max():.3g} at (x, y) = "
                     f"({centroid[0]:.2f}, {centroid[1]:.2f}); the outlet's edge is at x = {args.outlet / 2:g}, y = 0.")
    with open(os.path.join(args.out, "fields.md"), "w") as handle:
        handle.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
