"""The constraint operator H = R^{†T} B of (35) and its constraint points (§4.3.4–4.3.5).

Row block q of H holds the weighted strain rate at constraint point q, so that
γ = H u + k.  For discontinuous stresses (P1d, P2d) the points are those of
the Gauss rule that integrates the stress mass matrix exactly (R is then
square and invertible element by element, and H is assembled element by
element); for continuous P1 stresses they are the mesh vertices with the
trapezoidal (lumped) rule (R = I).
"""
import numpy as np
import scipy.sparse as sp
from skfem import Basis, ElementVector
from skfem.quadrature import get_quadrature

from ..rheology import drucker_prager as rheology
from .elements import lagrange, reference_cell


def _strain_vectors(basis):
    """χ⁻¹(D(φ_n)) at the quadrature points of ``basis``: (n_loc, n_el, n_qp, s)."""
    out = []
    for n in range(basis.Nbfun):
        grad = basis.basis[n][0].grad                      # (d, d, n_el, n_qp)
        strain = 0.5 * (grad + grad.swapaxes(0, 1))
        out.append(rheology.chi_inv(np.moveaxis(strain, (0, 1), (-2, -1))))
    return np.array(out)


def _reference_values(d, order, points):
    """Scalar Lagrange P_order basis on the reference simplex at ``points``:
    (n_loc, n_points)."""
    element = lagrange(d, order)
    return np.array([element.lbasis(points, i)[0] for i in range(element.doflocs.shape[0])])


def point_to_vertex(d, pair):
    """(d + 1, n_Q): a cell's point values λ_q → the values at its vertices of
    the stress field λ_h, the P_k d interpolant of the point values
    (discontinuous stresses: λ_h(x_q) = λ_q, and ∫ λ_h : D(u) is what the rows
    of H compute, Property 3)."""
    cpoints, _ = get_quadrature(reference_cell(d), pair.constraint_rule_order)
    r_inverse = np.linalg.inv(_reference_values(d, pair.stress_order, cpoints).T)
    return _reference_values(d, pair.stress_order, lagrange(d, 1).doflocs.T).T @ r_inverse


def constraint_operator(mesh, pair):
    """H = R^{†T} B (Property 3), the constraint points, their weights and
    elements (None for continuous stresses)."""
    d = mesh.dim()
    velocity = ElementVector(lagrange(d, pair.velocity_order))
    qpoints, qweights = get_quadrature(reference_cell(d), pair.strain_rule_order)
    strain_basis = Basis(mesh, velocity, quadrature=(qpoints, qweights))
    strain = _strain_vectors(strain_basis)                    # (n_v, n_el, n_p, s)
    phi = _reference_values(d, pair.stress_order, qpoints)   # (n_s, n_p)
    # B_e[i, c, n] = ∫_e α_i · 2 χ⁻¹(D(φ_n))_c   (the 2 is ⟨·,·⟩ = :/2), summed point by
    # point in einsum's order (the same bits) at half its time
    weighted = (strain * (2.0 * strain_basis.dx)[None, :, :, None]).transpose(1, 2, 3, 0)  # (e, p, c, n)
    b_local = np.empty((weighted.shape[0], len(phi), *weighted.shape[2:]))
    for i, alpha in enumerate(phi):
        b_local[:, i] = alpha[0] * weighted[:, 0]
        for p in range(1, len(alpha)):
            b_local[:, i] += alpha[p] * weighted[:, p]
    del strain, weighted                                      # (the memory: H is built from b_local)
    element_dofs = strain_basis.element_dofs.T                # (n_el, n_v)
    n_el, n_s, s, n_v = b_local.shape
    n_dofs = strain_basis.N

    if pair.discontinuous:
        cpoints, cweights = get_quadrature(reference_cell(d), pair.constraint_rule_order)
        r = _reference_values(d, pair.stress_order, cpoints).T   # R_ref (n_Q, n_s)
        if r.shape[0] != r.shape[1]:
            raise NotImplementedError("constraint rule and stress space differ in size")
        h_local = np.einsum("iq,eicn->eqcn", np.linalg.inv(r), b_local)   # R^{-T} B_e
        del b_local
        cbasis = (strain_basis if pair.constraint_rule_order == pair.strain_rule_order
                  else Basis(mesh, velocity, quadrature=(cpoints, cweights)))
        coords = np.moveaxis(np.asarray(cbasis.global_coordinates()), 0, -1).reshape(-1, d)
        weights = cbasis.dx.reshape(-1)
        del cbasis, strain_basis
        elements = np.repeat(np.arange(n_el), n_s)
        # each row (point, component) is one element's: CSR with its dofs sorted, no duplicates
        order = np.argsort(element_dofs, axis=1)
        values = np.take_along_axis(h_local, order[:, None, None, :], axis=3)
        del h_local
        index = np.int32 if n_el * n_s * s * n_v < 2 ** 31 else np.int64
        columns = np.broadcast_to(np.take_along_axis(element_dofs, order, axis=1).astype(index)[:, None, None, :],
                                  values.shape)
        n_rows = n_el * n_s * s
        H = sp.csr_matrix((values.ravel(), columns.ravel(), np.arange(0, n_rows * n_v + 1, n_v, dtype=index)),
                          shape=(n_rows, n_dofs))
        H.has_sorted_indices = True
    else:                                 # a vertex's rows sum over its elements
        rows = mesh.t.T[:, :, None, None] * s + np.arange(s)[None, None, :, None]
        coords = mesh.p.T.copy()
        lumped = np.einsum("ip,ep->ei", phi, strain_basis.dx)
        weights = np.bincount(mesh.t.T.ravel(), lumped.ravel(), minlength=mesh.p.shape[1])
        elements = None
        cols = np.broadcast_to(element_dofs[:, None, None, :], b_local.shape)
        rows = np.broadcast_to(rows, b_local.shape)
        H = sp.coo_matrix((b_local.ravel(), (rows.ravel(), cols.ravel())),
                          shape=(mesh.p.shape[1] * s, n_dofs)).tocsr()
    H.eliminate_zeros()
    return H, coords, weights, elements
