"""Closed-form solutions and the error norms measured against them.

Scaling of §4.1: viscous stress 2η D(u) with η = 1/Re, |τ| = √(τ:τ/2) so
that |τ| = |τ_xy| and |D(u)| = |u'|/2 in simple shear.

- Bingham plane Poiseuille (§6.1.1), channel |y| ≤ 1, gravity e_x:
  u_x = (Re/2)[(1 − Bi)² − (|y| − Bi)²] for Bi ≤ |y| ≤ 1, the plug value
  (Re/2)(1 − Bi)² for |y| ≤ Bi, and no flow for Bi ≥ 1.
- Bagnold layer (§6.1.3): a layer 0 ≤ y ≤ 1 on a rough incline, gravity
  g = (sin α, −cos α)|g| along the slope x and the normal y, free surface
  y = 1.  Equilibrium gives σ = (1 − y)[[g_y, g_x], [g_x, g_y]] (p = (1 − y)
  cos α) whether it flows or not; it flows where s = g_x + μ g_y
  = |g|(sin α − μ cos α) > 0, with u' = (s/η)(1 − y) at constant η
  (u = s Re (y − y²/2)) and u' = √(2s)(1 − y)^{1/2}, u = (2/3)√(2s)(1 − (1 − y)^{3/2})
  at η = |D(u)|.
"""
import numpy as np
from skfem import Functional
from skfem.helpers import grad

from ..errors import InputError


def poiseuille_velocity(y, re, bi):
    """u_x(y) of the Bingham plane Poiseuille flow."""
    if bi >= 1.0:
        return np.zeros_like(y)
    sheared = np.maximum(np.abs(y), bi)
    return 0.5 * re * ((1.0 - bi) ** 2 - (sheared - bi) ** 2)


def poiseuille_shear(y, re, bi):
    """du_x/dy of the Bingham plane Poiseuille flow."""
    if bi >= 1.0:
        return np.zeros_like(y)
    return -re * np.sign(y) * np.maximum(np.abs(y) - bi, 0.0)


def poiseuille_flux(re, bi):
    """∫_{-1}^{1} u_x dy = (Re/3)(1 − Bi)²(2 + Bi)."""
    return re / 3.0 * max(1.0 - bi, 0.0) ** 2 * (2.0 + bi)


def whole(value, op):
    """The ``reduce`` of a basis holding the whole mesh: nothing to combine."""
    return value


def shear_flow_errors(basis, u, velocity, shear, top_speed, reduce=whole):
    """Relative L∞ and H¹ errors of the dof vector u against the shear flow
    u = (velocity(y), 0[, 0]) with du_x/dy = shear(y) (2D, or a 3D slab) and
    max |u| = top_speed.

    L∞ over the Lagrange nodes and the quadrature points of ``basis``; H¹
    (full norm) by quadrature; both divided by the same norm of the exact
    solution (absolute errors, ``linf_abs`` and ``h1_abs``, where it is zero).
    ``reduce(value, "max" | "sum")`` combines the parts of the ranks when
    ``basis`` holds one rank's cells.
    """
    d = basis.mesh.dim()
    exact_nodes = velocity(basis.doflocs[1, ::d])
    linf = np.abs(np.concatenate([u[0::d] - exact_nodes] + [u[i::d] for i in range(1, d)])).max()
    uh = basis.interpolate(u)
    y_q = np.asarray(basis.global_coordinates())[1]
    values = np.asarray(uh)
    linf = max(linf, np.abs(values[0] - velocity(y_q)).max(), *(np.abs(values[i]).max() for i in range(1, d)))

    @Functional
    def h1_error(w):
        y = w.x[1]
        g = grad(w["uh"])
        total = (w["uh"][0] - velocity(y)) ** 2 + sum(w["uh"][i] ** 2 for i in range(1, d))
        for i in range(d):
            for j in range(d):
                total = total + (g[i, j] - (shear(y) if (i, j) == (0, 1) else 0.0)) ** 2
        return total

    @Functional
    def h1_exact(w):
        return velocity(w.x[1]) ** 2 + shear(w.x[1]) ** 2

    linf, h1 = reduce(float(linf), "max"), np.sqrt(reduce(float(h1_error.assemble(basis, uh=uh)), "sum"))
    if top_speed == 0.0:
        return {"linf_abs": linf, "h1_abs": float(h1)}
    return {"linf": linf / top_speed, "h1": float(h1 / np.sqrt(reduce(float(h1_exact.assemble(basis)), "sum")))}


def poiseuille_errors(basis, u, case, reduce=whole):
    re, bi = case["rheology"]["re"], case["rheology"]["bi"]
    return shear_flow_errors(basis, u, lambda y: poiseuille_velocity(y, re, bi),
                             lambda y: poiseuille_shear(y, re, bi), poiseuille_velocity(np.zeros(1), re, bi)[0],
                             reduce)


def bagnold_driving(case):
    """s = g_x + μ g_y, the gravity along the slope beyond friction's share
    (> 0: the layer flows); InputError unless the case is a Bagnold layer."""
    gravity = case["forcing"]["gravity"]
    if len(gravity) != 2 or not gravity[1] < 0:
        raise InputError(f"the bagnold reference needs 2D gravity (sin a, -cos a) into the incline, got {gravity}")
    if case["rheology"]["bi"] != 0:
        raise InputError("the bagnold reference has no yield stress beyond friction: rheology.bi must be 0")
    return gravity[0] + case["rheology"]["mu"] * gravity[1]


def bagnold_profile(y, case):
    """(u_x(y), du_x/dy(y)) of the Bagnold layer of ``case``: η = 1/Re, or
    η = |D(u)| with [viscosity] law = "strain_rate"."""
    s = max(bagnold_driving(case), 0.0)
    depth = np.clip(1.0 - np.asarray(y, dtype=float), 0.0, 1.0)
    if case.get("viscosity", {}).get("law") == "strain_rate":
        root = np.sqrt(2.0 * s)
        return 2.0 / 3.0 * root * (1.0 - depth ** 1.5), root * np.sqrt(depth)
    re = case["rheology"]["re"]
    return s * re * (1.0 - depth ** 2) / 2.0, s * re * depth


def bagnold_stress(case):
    """σ(x) of the Bagnold layer (the upstream and downstream σ_ext), (2, 2, ...)."""
    gx, gy = case["forcing"]["gravity"]

    def sigma(x):
        depth = 1.0 - x[1]
        return np.array([[gy * depth, gx * depth], [gx * depth, gy * depth]])
    return sigma


def bagnold_errors(basis, u, case, reduce=whole):
    y = basis.doflocs[1]
    if reduce(float(y.min()), "min") < -1e-12 or reduce(float(y.max()), "max") > 1.0 + 1e-12:
        raise InputError(f"the bagnold reference is a layer 0 <= y <= 1, the mesh spans y in [{y.min()}, {y.max()}]")
    return shear_flow_errors(basis, u, lambda y: bagnold_profile(y, case)[0], lambda y: bagnold_profile(y, case)[1],
                             float(bagnold_profile(1.0, case)[0]), reduce)


REFERENCES = {"poiseuille": poiseuille_errors, "bagnold": bagnold_errors}
STRESSES = {"bagnold": bagnold_stress}      # closed forms a boundary's traction = "reference" takes σ_ext from


def errors(kind, basis, u, case, reduce=whole):
    if kind not in REFERENCES:
        raise InputError(f"unknown reference kind {kind!r}; known: {', '.join(REFERENCES)}")
    return REFERENCES[kind](basis, u, case, reduce)


def reference_stress(case):
    """σ_ext(x) of the case's closed form, for ``traction = "reference"``."""
    kind = case.get("reference", {}).get("kind")
    if kind not in STRESSES:
        raise InputError(f'traction = "reference" needs a [reference] kind with a stress field '
                         f"({', '.join(STRESSES)}), got {kind!r}")
    bagnold_driving(case)
    return STRESSES[kind](case)
