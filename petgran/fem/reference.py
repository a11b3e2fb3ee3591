"""Closed-form solutions and the error norms measured against them.

Bingham plane Poiseuille (§6.1.1), channel |y| ≤ 1, gravity e_x, scaling of
§4.1 (viscous stress 2/Re D(u), |τ| = √(τ:τ/2) so |τ| = |τ_xy| in shear):
u_x = (Re/2)[(1 − Bi)² − (|y| − Bi)²] for Bi ≤ |y| ≤ 1, the plug value
(Re/2)(1 − Bi)² for |y| ≤ Bi, and no flow for Bi ≥ 1.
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


def poiseuille_errors(basis, u, re, bi):
    """Relative L∞ and H¹ velocity errors of the dof vector u.

    L∞ over the Lagrange nodes and the quadrature points of ``basis``; H¹
    (full norm) by quadrature; both divided by the same norm of the exact
    solution.
    """
    y_nodes = basis.doflocs[1, ::2]
    exact_nodes = poiseuille_velocity(y_nodes, re, bi)
    linf = np.abs(np.concatenate([u[0::2] - exact_nodes, u[1::2]])).max()
    uh = basis.interpolate(u)
    y_q = np.asarray(basis.global_coordinates())[1]
    linf = max(linf, np.abs(np.asarray(uh)[0] - poiseuille_velocity(y_q, re, bi)).max(),
               np.abs(np.asarray(uh)[1]).max())

    @Functional
    def h1_error(w):
        y = w.x[1]
        ex, dex = poiseuille_velocity(y, re, bi), poiseuille_shear(y, re, bi)
        g = grad(w["uh"])
        return ((w["uh"][0] - ex) ** 2 + w["uh"][1] ** 2
                + g[0, 0] ** 2 + (g[0, 1] - dex) ** 2 + g[1, 0] ** 2 + g[1, 1] ** 2)

    @Functional
    def h1_exact(w):
        y = w.x[1]
        return poiseuille_velocity(y, re, bi) ** 2 + poiseuille_shear(y, re, bi) ** 2

    scale_inf = poiseuille_velocity(np.zeros(1), re, bi)[0]
    scale_h1 = np.sqrt(h1_exact.assemble(basis))
    if scale_inf == 0.0:
        return {"linf_abs": float(linf), "h1_abs": float(np.sqrt(h1_error.assemble(basis, uh=uh)))}
    return {"linf": float(linf / scale_inf),
            "h1": float(np.sqrt(h1_error.assemble(basis, uh=uh)) / scale_h1)}


REFERENCES = {"poiseuille": poiseuille_errors}


def errors(kind, basis, u, rheology):
    if kind not in REFERENCES:
        raise InputError(f"unknown reference kind {kind!r}; known: {', '.join(REFERENCES)}")
    return REFERENCES[kind](basis, u, rheology["re"], rheology["bi"])
