"""Fields a user reads, from the solution vectors: velocity, stress, pressure.

The stress is written as what the solver computed: λ at the constraint
points, where the law was enforced.  A cell value is the weighted mean of
its constraint points (Σ w_q λ_q / Σ w_q): the cone K is convex, so the cell
value satisfies the yield condition wherever its points do.  Continuous
stresses (P1-P1) live at the vertices, which are their constraint points.
The stress is the paper's λ = pI − τ (compression positive), as the
Cartesian tensor χ(λ) (Def. 1); p = Tr(λ)/d (eq. 12a).
"""
import numpy as np
from skfem import FacetBasis, LinearForm
from skfem.helpers import sym_grad

from ..rheology import drucker_prager as rheology


def vertex_velocity(disc, u):
    """Velocity at the mesh vertices, (n_vertices, d), from the dof vector."""
    return u[disc.basis.nodal_dofs].T


def strain_rate_norm(basis, u):
    """|D(u)| = √(D:D/2) (|D| = |u'|/2 in shear) at the quadrature points of ``basis``, (n_el, n_qp)."""
    strain = np.asarray(sym_grad(basis.interpolate(u)))
    return np.sqrt(0.5 * np.einsum("ij...,ij...->...", strain, strain))


def pressure(stress):
    """p = Tr(λ)/d = λ_N √(2/d) (eq. 12a) of stress vectors (..., s)."""
    d = 2 if stress.shape[-1] == 3 else 3
    return rheology.normal(stress) * np.sqrt(2.0 / d)


def tensor(stress):
    """The Cartesian tensors χ(λ) of stress vectors (n, s), padded to (n, 3, 3)
    so that a viewer reads a tensor in 2D too (zero third row and column)."""
    sigma = rheology.chi(stress)
    d = sigma.shape[-1]
    out = np.zeros((len(stress), 3, 3))
    out[:, :d, :d] = sigma
    return out


def cell_stress(disc, lam):
    """Stress vectors per cell, (n_cells, s): the weighted mean of each cell's
    constraint points (discontinuous stresses only)."""
    s = disc.stress_size
    n_el = disc.mesh.t.shape[1]
    w = disc.point_weights.reshape(n_el, -1)
    lam = lam.reshape(n_el, -1, s)
    return np.einsum("eq,eqc->ec", w, lam) / w.sum(axis=1)[:, None]


def stress_fields(disc, lam):
    """The written stress fields: ({vertex fields}, {cell fields}) with
    ``stress`` (the tensor χ(λ)) and ``pressure``, per cell for discontinuous
    stresses and per vertex for continuous ones."""
    lam = lam.reshape(-1, disc.stress_size)
    values = cell_stress(disc, lam) if disc.pair.discontinuous else lam
    fields = {"stress": tensor(values), "pressure": pressure(values)}
    return ({}, fields) if disc.pair.discontinuous else (fields, {})


def flux_functional(disc, name):
    """The vector q with q·u = ∫_name u·n ds, the flux of u out through the
    boundary ``name`` (the outlet's discharge rate)."""
    mesh = disc.mesh
    fbasis = FacetBasis(mesh, disc.basis.elem, facets=mesh.boundaries[name], intorder=2 * disc.pair.velocity_order)

    @LinearForm
    def normal_component(v, w):
        return sum(v[i] * w.n[i] for i in range(mesh.dim()))

    return normal_component.assemble(fbasis)
