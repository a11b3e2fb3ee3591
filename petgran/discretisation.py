"""Finite-element discretisation of the creeping problem (§4.3), with scikit-fem.

Produces, as scipy sparse matrices and numpy arrays in scikit-fem's numbering:

- ``A``  viscous form a(u, v) of Prop. 1 (plus M/Δt for inertia, §5.2),
  velocity dofs interleaved by node (block size d);
- ``H``  the constraint operator H = R^{†T} B of (35): row block q holds
  the weighted strain rate at constraint point q, so that γ = H u + k;
- ``l``  gravity and boundary tractions (eq. 23), and the Dirichlet data.

Constraint points (§4.3.4–4.3.5): for discontinuous stresses (P1d, P2d) the
points of the Gauss rule that integrates the stress mass matrix exactly
(then R is square and invertible element by element); for continuous P1
stresses the mesh vertices with the trapezoidal (lumped) rule (R = I).
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from skfem import (Basis, ElementTriP1, ElementTriP2, ElementTriP3,
                   ElementTriP4, ElementVector, FacetBasis, LinearForm)
from skfem.helpers import div, sym_grad
from skfem.quadrature import get_quadrature
from skfem.refdom import RefTri

from . import rheology
from .errors import InputError

_LAGRANGE = {1: ElementTriP1, 2: ElementTriP2, 3: ElementTriP3, 4: ElementTriP4}


@dataclass(frozen=True)
class ElementPair:
    """A velocity/stress pair of §6.1.2: Lagrange P_k velocity, P_m stress."""
    velocity_order: int
    stress_order: int
    discontinuous: bool

    @property
    def constraint_rule_order(self):
        """Gauss rule exact for the stress mass matrix (degree 2m)."""
        return 2 * self.stress_order

    @property
    def strain_rule_order(self):
        """Rule exact for b(σ, v) = ∫ D(v):σ (degree k - 1 + m)."""
        return max(self.velocity_order - 1 + self.stress_order, 1)


ELEMENT_PAIRS = {
    "P1-P1": ElementPair(1, 1, False),
    "P2-P1": ElementPair(2, 1, False),
    "P2-P1d": ElementPair(2, 1, True),
    "P3-P2d": ElementPair(3, 2, True),
    "P4-P1d": ElementPair(4, 1, True),
}


def element_pair(name):
    try:
        return ELEMENT_PAIRS[name]
    except KeyError:
        raise InputError(f"unknown element pair {name!r}; known pairs: {', '.join(ELEMENT_PAIRS)}") from None


@dataclass
class Discretisation:
    """Everything the algebra layer needs, in scikit-fem numbering."""
    mesh: object
    pair: ElementPair
    basis: Basis               # velocity basis
    A: sp.csr_matrix           # (n_u, n_u), Dirichlet rows/columns not yet eliminated
    H: sp.csr_matrix           # (s n_Q, n_u)
    l: np.ndarray              # (n_u,)
    dirichlet_dofs: np.ndarray
    dirichlet_values: np.ndarray
    point_coords: np.ndarray   # (n_Q, d) constraint points
    point_weights: np.ndarray  # (n_Q,) w_q: γ_q = 2 w_q χ⁻¹(D(u)(x_q))
    point_elements: np.ndarray | None  # (n_Q,) element of each point (discontinuous) or None
    stress_nodal: np.ndarray | None    # (n_loc, n_Q_loc) R⁻¹ per element, to go from points to stress nodes

    @property
    def dim(self):
        return self.mesh.dim()

    @property
    def stress_size(self):
        return rheology.stress_size(self.dim)

    @property
    def n_points(self):
        return len(self.point_weights)


def _strain_vectors(basis):
    """χ⁻¹(D(φ_n)) at the quadrature points of ``basis``: (n_loc, n_el, n_qp, s)."""
    out = []
    for n in range(basis.Nbfun):
        grad = basis.basis[n][0].grad                      # (d, d, n_el, n_qp)
        strain = 0.5 * (grad + grad.swapaxes(0, 1))
        out.append(rheology.chi_inv(np.moveaxis(strain, (0, 1), (-2, -1))))
    return np.array(out)


def _element_gram(basis, terms):
    """The matrix of Σ_k c_k ∫ f_k(φ_j) · f_k(φ_i), as CSR; ``terms`` are pairs
    (f_k, c_k) with f_k a field of a basis function (value, divergence,
    symmetric gradient).  Each f_k is evaluated once per local basis function
    and each pair i ≤ j contracted once: on the silo Mesh 4 this takes half
    the time of scikit-fem's BilinearForm, which evaluates the whole form for
    each of the 144 pairs of P2 vector functions (1.2 s against 2.2 s).
    """
    terms = [(f, c) for f, c in terms if c != 0.0]
    shape = basis.dx.shape                                   # (n_el, n_qp)
    parts = [[np.reshape(f(field[0]), (-1, *shape)) for f, _ in terms] for field in basis.basis]
    fields = [np.concatenate(p) for p in parts]              # (components, n_el, n_qp) each
    weights = np.concatenate([np.full(len(p), c) for p, (_, c) in zip(parts[0], terms)])
    weights = weights[:, None, None] * basis.dx
    n = len(fields)
    local = np.empty((shape[0], n, n))
    for i in range(n):
        weighted = weights * fields[i]
        for j in range(i, n):
            local[:, i, j] = local[:, j, i] = np.einsum("ceq,ceq->e", weighted, fields[j])
    dofs = basis.element_dofs.T                              # (n_el, n)
    rows = np.broadcast_to(dofs[:, :, None], local.shape)
    cols = np.broadcast_to(dofs[:, None, :], local.shape)
    return sp.coo_matrix((local.ravel(), (rows.ravel(), cols.ravel())), shape=(basis.N, basis.N)).tocsr()


def _reference_values(order, points):
    """Scalar Lagrange P_order basis on the reference triangle at ``points``:
    (n_loc, n_points)."""
    element = _LAGRANGE[order]()
    return np.array([element.lbasis(points, i)[0] for i in range(element.doflocs.shape[0])])


def _constraint_operator(mesh, pair):
    """H = R^{†T} B (Property 3), the constraint points and their weights."""
    velocity = ElementVector(_LAGRANGE[pair.velocity_order]())
    qpoints, qweights = get_quadrature(RefTri, pair.strain_rule_order)
    strain_basis = Basis(mesh, velocity, quadrature=(qpoints, qweights))
    strain = _strain_vectors(strain_basis)                    # (n_v, n_el, n_p, s)
    phi = _reference_values(pair.stress_order, qpoints)       # (n_s, n_p)
    # B_e[i, c, n] = ∫_e α_i · 2 χ⁻¹(D(φ_n))_c   (the 2 is ⟨·,·⟩ = :/2), summed point by
    # point in einsum's order (the same bits) at half its time
    weighted = (strain * (2.0 * strain_basis.dx)[None, :, :, None]).transpose(1, 2, 3, 0)  # (e, p, c, n)
    b_local = np.empty((weighted.shape[0], len(phi), *weighted.shape[2:]))
    for i, alpha in enumerate(phi):
        b_local[:, i] = alpha[0] * weighted[:, 0]
        for p in range(1, len(alpha)):
            b_local[:, i] += alpha[p] * weighted[:, p]
    element_dofs = strain_basis.element_dofs.T                # (n_el, n_v)
    n_el, n_s, s, n_v = b_local.shape

    if pair.discontinuous:
        cpoints, cweights = get_quadrature(RefTri, pair.constraint_rule_order)
        r = _reference_values(pair.stress_order, cpoints).T     # R_ref (n_Q, n_s)
        if r.shape[0] != r.shape[1]:
            raise NotImplementedError("constraint rule and stress space differ in size")
        nodal = np.linalg.inv(r)          # stress nodal values from point values
        h_local = np.einsum("iq,eicn->eqcn", nodal, b_local)   # R^{-T} B_e
        cbasis = (strain_basis if pair.constraint_rule_order == pair.strain_rule_order
                  else Basis(mesh, velocity, quadrature=(cpoints, cweights)))
        coords = np.moveaxis(np.asarray(cbasis.global_coordinates()), 0, -1).reshape(-1, mesh.dim())
        weights = cbasis.dx.reshape(-1)
        elements = np.repeat(np.arange(n_el), n_s)
        # each row (point, component) is one element's: CSR with its dofs sorted, no duplicates
        order = np.argsort(element_dofs, axis=1)
        values = np.take_along_axis(h_local, order[:, None, None, :], axis=3)
        columns = np.broadcast_to(np.take_along_axis(element_dofs, order, axis=1)[:, None, None, :],
                                  values.shape)
        n_rows = n_el * n_s * s
        H = sp.csr_matrix((values.ravel(), columns.ravel(), np.arange(0, n_rows * n_v + 1, n_v)),
                          shape=(n_rows, strain_basis.N))
        H.has_sorted_indices = True
    else:                                 # a vertex's rows sum over its elements
        rows = mesh.t.T[:, :, None, None] * s + np.arange(s)[None, None, :, None]
        coords = mesh.p.T.copy()
        lumped = np.einsum("ip,ep->ei", phi, strain_basis.dx)
        weights = np.bincount(mesh.t.T.ravel(), lumped.ravel(), minlength=mesh.p.shape[1])
        elements, nodal = None, None
        cols = np.broadcast_to(element_dofs[:, None, None, :], b_local.shape)
        rows = np.broadcast_to(rows, b_local.shape)
        H = sp.coo_matrix((b_local.ravel(), (rows.ravel(), cols.ravel())),
                          shape=(mesh.p.shape[1] * s, strain_basis.N)).tocsr()
    H.eliminate_zeros()
    return H, coords, weights, elements, nodal


def discretise(mesh, element, re, bulk=1.0, gravity=(0.0, -1.0), boundaries=None,
               inverse_dt=0.0):
    """Assemble the creeping problem (35) on ``mesh``.

    Parameters
    ----------
    element : str
        Element pair name, one of ``ELEMENT_PAIRS``.
    re, bulk : float
        Reynolds number (viscous factor 2/Re) and bulk parameter b (Prop. 1).
    gravity : sequence of float
        The body force e_g (dimensionless, eq. 23).
    boundaries : dict
        name -> {"ux": value, "uy": value, "traction": [tx, ty], "pressure": p}.
        A velocity component given is Dirichlet; the others are natural.
    inverse_dt : float
        1/Δt of the characteristics scheme (§5.2); adds M/Δt to A.
    """
    pair = element_pair(element)
    if not re > 0:
        raise InputError(f"Reynolds number must be positive, got {re}")
    if bulk < 0:
        raise InputError(f"bulk parameter b must be non-negative, got {bulk}")
    d = mesh.dim()
    basis = Basis(mesh, ElementVector(_LAGRANGE[pair.velocity_order]()),
                  intorder=2 * pair.velocity_order)
    viscous_factor, divergence_factor = 2.0 / re, (bulk - 1.0) / d
    g = np.asarray(gravity, dtype=float)

    @LinearForm
    def body_force(v, w):
        return g[0] * v[0] + g[1] * v[1]

    # a(u, v) = 2/Re ∫ D⁰(u):D⁰(v) + (b/d) div u div v  (Prop. 1), plus M/Δt (§5.2)
    A = _element_gram(basis, [(sym_grad, viscous_factor), (div, viscous_factor * divergence_factor),
                              (np.asarray, inverse_dt)])  # np.asarray: the value
    l = body_force.assemble(basis)

    dirichlet_dofs, dirichlet_values = [], []
    for name, bc in (boundaries or {}).items():
        if name not in (mesh.boundaries or {}):
            known = ", ".join(sorted(mesh.boundaries or {})) or "none"
            raise InputError(f"boundary {name!r} of the case is not on the mesh (mesh boundaries: {known})")
        dofs = basis.get_dofs(name)
        for component, key in enumerate(("ux", "uy")):
            if key in bc:
                idx = dofs.all(f"u^{component + 1}")
                dirichlet_dofs.append(idx)
                dirichlet_values.append(np.full(len(idx), float(bc[key])))
        if "traction" in bc or "pressure" in bc:
            l = l + _boundary_force(mesh, basis, name, bc, 2 * pair.velocity_order)
    if dirichlet_dofs:
        dofs = np.concatenate(dirichlet_dofs)
        values = np.concatenate(dirichlet_values)
        dofs, first = np.unique(dofs, return_index=True)
        values = values[first]
    else:
        dofs, values = np.zeros(0, dtype=np.int64), np.zeros(0)

    H, coords, weights, elements, nodal = _constraint_operator(mesh, pair)
    return Discretisation(mesh=mesh, pair=pair, basis=basis, A=A, H=H, l=l,
                          dirichlet_dofs=dofs, dirichlet_values=values,
                          point_coords=coords, point_weights=weights,
                          point_elements=elements, stress_nodal=nodal)


def _boundary_force(mesh, basis, name, bc, intorder):
    """∫_{B_N} t·v with t = traction − p_ext n  (the −σ_ext n of eq. 21/23)."""
    fbasis = FacetBasis(mesh, basis.elem, facets=mesh.boundaries[name], intorder=intorder)
    t = np.asarray(bc.get("traction", (0.0, 0.0)), dtype=float)
    p = float(bc.get("pressure", 0.0))

    @LinearForm
    def surface_force(v, w):
        return (t[0] - p * w.n[0]) * v[0] + (t[1] - p * w.n[1]) * v[1]

    return surface_force.assemble(fbasis)


def vertex_velocity(disc, u):
    """Velocity at the mesh vertices, (n_vertices, d), from the dof vector."""
    return u[disc.basis.nodal_dofs].T


def vertex_stress(disc, lam):
    """Stress vectors at the vertices, (n_vertices, s): nodal values of the
    stress field (R⁻¹ per element for discontinuous stresses), averaged
    over the elements around each vertex."""
    s = disc.stress_size
    lam = lam.reshape(-1, s)
    if not disc.pair.discontinuous:
        return lam
    n_el = disc.mesh.t.shape[1]
    nodal = np.einsum("iq,eqc->eic", disc.stress_nodal, lam.reshape(n_el, -1, s))
    corners = disc.mesh.t.shape[0]
    total = np.zeros((disc.mesh.p.shape[1], s))
    np.add.at(total, disc.mesh.t.T, nodal[:, :corners])
    count = np.bincount(disc.mesh.t.ravel(), minlength=disc.mesh.p.shape[1])
    return total / count[:, None]


def pressure(stress):
    """p = Tr(λ)/d = λ_N √(2/d)  (eq. 12a)."""
    d = 2 if stress.shape[-1] == 3 else 3
    return rheology.normal(stress) * np.sqrt(2.0 / d)


def eliminate_dirichlet(disc):
    """Symmetric elimination of the Dirichlet dofs (the lift u_D* of §4.3.2).

    Returns ``A, H, l, k`` with A's Dirichlet rows and columns replaced by
    the identity and l holding the Dirichlet values there, so A⁻¹(Hᵀλ + l)
    is the full velocity; H's Dirichlet columns are zeroed so W = H A⁻¹ Hᵀ
    stays symmetric, and k = H_D u_D is the lift's strain rate (k of 32b).
    """
    n = disc.A.shape[0]
    dofs, values = disc.dirichlet_dofs, disc.dirichlet_values
    u_d = np.zeros(n)
    u_d[dofs] = values
    keep = np.ones(n)
    keep[dofs] = 0.0
    A, H = disc.A.tocsr(copy=True), disc.H.tocsr(copy=True)
    A.data *= keep[A.indices] * np.repeat(keep, np.diff(A.indptr))
    A.eliminate_zeros()
    A = (A + sp.diags(1.0 - keep)).tocsr()
    l = disc.l - disc.A @ u_d
    l[dofs] = values
    H.data *= keep[H.indices]
    H.eliminate_zeros()
    k = disc.H @ u_d
    return A, H, l, k
