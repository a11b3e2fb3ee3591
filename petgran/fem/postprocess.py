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
from .constraints import point_to_vertex
from .elements import lagrange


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
    if len(mesh.boundaries[name]) == 0:           # (a rank's cells away from that boundary)
        return np.zeros(disc.basis.N)
    fbasis = FacetBasis(mesh, disc.basis.elem, facets=mesh.boundaries[name], intorder=2 * disc.pair.velocity_order)

    @LinearForm
    def normal_component(v, w):
        return sum(v[i] * w.n[i] for i in range(mesh.dim()))

    return normal_component.assemble(fbasis)


def recovered_stress(disc, lam, vertex_sum=None):
    """Stress vectors at the vertices, (n_vertices, s): for discontinuous
    stresses the mean, over the cells around a vertex, of λ_h there (λ_h the
    P_k d interpolant of the point values).  λ is not unique (W = H A⁻¹ Hᵀ is
    rank-deficient): λ_h carries modes of ker Hᵀ that change from cell to
    cell, which the average filters out and a trace on a boundary picks up
    (the Bagnold bed's force is 2 % off from λ_h, 0.1 % from this field).
    ``vertex_sum`` adds the other ranks' cells when ``disc`` holds one rank's."""
    lam = lam.reshape(-1, disc.stress_size)
    if not disc.pair.discontinuous:
        return lam
    t = disc.mesh.t
    at_vertices = np.einsum("kq,eqc->ekc", point_to_vertex(disc.dim, disc.pair), lam.reshape(t.shape[1], -1, lam.shape[1]))
    total = np.zeros((disc.mesh.p.shape[1], lam.shape[1] + 1))
    np.add.at(total, t.T.ravel(), np.column_stack([at_vertices.reshape(-1, lam.shape[1]),
                                                   np.ones(at_vertices.shape[0] * at_vertices.shape[1])]))
    if vertex_sum is not None:
        total = vertex_sum(total)
    return total[:, :-1] / total[:, -1:]


def boundary_force(disc, u, lam, name, viscosity, bulk=1.0, vertex_sum=None):
    """The force the grains exert on the boundary ``name`` from the stresses:
    ∫ (χ(λ*) − 2η D^b(u)) n ds with n the outward normal of the grains'
    domain, i.e. −∫ σ n (the drag F_D = ∫ λ n_O · e_x of §6.3.1, with its
    viscous part); λ* the P1 field of :func:`recovered_stress`, η =
    ``viscosity`` (1/Re), D^b = D + (b − 1)/d tr(D) I.  The facets are the
    straight sides of the mesh, where the boundary is."""
    mesh, d = disc.mesh, disc.dim
    if len(mesh.boundaries[name]) == 0:           # (a rank's cells away from that boundary)
        return np.zeros(d)
    order = 2 * disc.pair.velocity_order
    ubasis = FacetBasis(mesh, disc.basis.elem, facets=mesh.boundaries[name], intorder=order)
    sbasis = FacetBasis(mesh, lagrange(d, 1), facets=mesh.boundaries[name], intorder=order)
    vertex = recovered_stress(disc, lam, vertex_sum)
    stress = np.stack([np.asarray(sbasis.interpolate(vertex[:, c])) for c in range(vertex.shape[1])], axis=-1)
    sigma_lam = np.moveaxis(rheology.chi(stress), (-2, -1), (0, 1))
    strain = np.asarray(sym_grad(ubasis.interpolate(u)))
    trace = np.trace(strain, axis1=0, axis2=1)
    viscous = 2.0 * viscosity * (strain + (bulk - 1.0) / d * trace * np.eye(d)[:, :, None, None])
    traction = np.einsum("ij...,j...->i...", sigma_lam - viscous, np.asarray(ubasis.normals))
    return np.einsum("ifq,fq->i", traction, ubasis.dx)


def momentum_residual(disc, u, lam):
    """A u − l − Hᵀλ, the residual of (35a) with A, l and H before the
    Dirichlet elimination: minus the forces the walls exert on the grains
    through the test functions of the Dirichlet dofs."""
    return disc.A @ u - disc.l - disc.H.T @ np.ravel(lam)


def boundary_reaction(disc, u, lam, name):
    """The force of the grains on the boundary ``name`` from the discrete
    momentum balance: minus the residual of (35a) summed per component over
    the boundary's velocity dofs (where u is given).  Over all Dirichlet
    boundaries these sum to gravity plus the surface forces: the whole
    domain's balance."""
    return -boundary_components(disc, name) @ momentum_residual(disc, u, lam)


def boundary_components(disc, name):
    """(d, n_u): per velocity component, 1 at the boundary's dofs of that component."""
    dofs = disc.basis.get_dofs(name)
    marks = np.zeros((disc.dim, disc.basis.N))
    for c in range(disc.dim):
        marks[c, dofs.all(f"u^{c + 1}")] = 1.0
    return marks
