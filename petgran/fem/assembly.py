"""Assembly of the creeping problem (35) with scikit-fem (§4.3).

Produces, as scipy sparse matrices and numpy arrays in scikit-fem's numbering:

- ``A``  viscous form a(u, v) of Prop. 1 (plus M/Δt for inertia, §5.2),
  velocity dofs interleaved by node (block size d);
- ``H``  the constraint operator of (35) (:mod:`.constraints`);
- ``l``  gravity and boundary tractions (eq. 23), and the Dirichlet data.
"""
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from skfem import Basis, ElementVector, FacetBasis, LinearForm
from skfem.helpers import div, sym_grad

from ..errors import InputError
from ..rheology import drucker_prager as rheology
from .constraints import constraint_operator
from .elements import VELOCITY_COMPONENTS, ElementPair, element_pair, lagrange, velocity_components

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
    dirichlet_boundary: np.ndarray   # which boundary (its place in the case) set each value
    point_coords: np.ndarray   # (n_Q, d) constraint points
    point_weights: np.ndarray  # (n_Q,) w_q: γ_q = 2 w_q χ⁻¹(D(u)(x_q))
    point_elements: np.ndarray | None  # (n_Q,) element of each point (discontinuous) or None

    @property
    def dim(self):
        return self.mesh.dim()

    @property
    def stress_size(self):
        return rheology.stress_size(self.dim)

    @property
    def n_points(self):
        return len(self.point_weights)


def _element_gram(basis, terms):
    """The matrix of Σ_k ∫ c_k f_k(φ_j) · f_k(φ_i), as CSR; ``terms`` are pairs
    (f_k, c_k) with f_k a field of a basis function (value, divergence,
    symmetric gradient) and c_k a number or its values at the quadrature
    points (n_el, n_qp).  Each f_k is evaluated once per local basis function
    and each pair i ≤ j contracted once, where scikit-fem's BilinearForm
    evaluates the whole form for each pair of P2 vector functions (twice the
    time, bench/README.md).
    """
    terms = [(f, c) for f, c in terms if np.any(c != 0.0)]
    shape = basis.dx.shape                                   # (n_el, n_qp)
    fields, counts = [], None                                # (components, n_el, n_qp) each
    for field in basis.basis:
        parts = [np.reshape(f(field[0]), (-1, *shape)) for f, _ in terms]
        counts = counts or [len(p) for p in parts]
        fields.append(np.concatenate(parts))
        del parts                                            # (the memory: one function's at a time)
    weights = np.concatenate([np.broadcast_to(c * basis.dx, (k, *shape)) for k, (_, c) in zip(counts, terms)])
    n = len(fields)
    local = np.empty((shape[0], n, n))
    for i in range(n):
        weighted = weights * fields[i]
        for j in range(i, n):
            local[:, i, j] = local[:, j, i] = np.einsum("ceq,ceq->e", weighted, fields[j])
    del fields, weights, weighted
    dofs = basis.element_dofs.T.astype(np.int32 if basis.N < 2 ** 31 else np.int64)  # (n_el, n)
    rows = np.broadcast_to(dofs[:, :, None], local.shape)
    cols = np.broadcast_to(dofs[:, None, :], local.shape)
    return sp.coo_matrix((local.ravel(), (rows.ravel(), cols.ravel())), shape=(basis.N, basis.N)).tocsr()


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
        name -> {"ux": value, "uy": value, "traction": [tx, ty] or σ(x), "pressure": p}
        (the velocity keys of :func:`.elements.velocity_components`).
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
    basis = Basis(mesh, ElementVector(lagrange(d, pair.velocity_order)), intorder=2 * pair.velocity_order)
    g = np.asarray(gravity, dtype=float)
    if g.shape != (d,):
        raise InputError(f"gravity needs {d} components on a {d}D mesh, got {list(gravity)}")

    @LinearForm
    def body_force(v, w):
        return sum(g[i] * v[i] for i in range(d))

    A = viscous_form(basis, 1.0 / re, bulk, inverse_dt)
    l = body_force.assemble(basis)

    dirichlet_dofs, dirichlet_values, dirichlet_boundary = [], [], []
    for place, (name, bc) in enumerate((boundaries or {}).items()):
        if name not in (mesh.boundaries or {}):
            known = ", ".join(sorted(mesh.boundaries or {})) or "none"
            raise InputError(f"boundary {name!r} of the case is not on the mesh (mesh boundaries: {known})")
        extra = sorted(set(bc) & set(VELOCITY_COMPONENTS[d:]))
        if extra:
            raise InputError(f"boundary.{name}.{extra[0]}: a {d}D mesh has no such velocity component")
        dofs = basis.get_dofs(name)
        for component, key in enumerate(velocity_components(d)):
            if key in bc:
                idx = dofs.all(f"u^{component + 1}")
                dirichlet_dofs.append(idx)
                dirichlet_values.append(np.full(len(idx), float(bc[key])))
                dirichlet_boundary.append(np.full(len(idx), place))
        if "traction" in bc or "pressure" in bc:
            l = l + _boundary_force(mesh, basis, name, bc, 2 * pair.velocity_order)
    if dirichlet_dofs:             # where boundaries meet, the first in the case sets the value
        dofs, first = np.unique(np.concatenate(dirichlet_dofs), return_index=True)
        values, places = np.concatenate(dirichlet_values)[first], np.concatenate(dirichlet_boundary)[first]
    else:
        dofs, values, places = np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0, dtype=np.int64)

    H, coords, weights, elements = constraint_operator(mesh, pair)
    return Discretisation(mesh=mesh, pair=pair, basis=basis, A=A, H=H, l=l,
                          dirichlet_dofs=dofs, dirichlet_values=values, dirichlet_boundary=places,
                          point_coords=coords, point_weights=weights,
                          point_elements=elements)


def viscous_form(basis, viscosity, bulk=1.0, inverse_dt=0.0):
    """A of a(u, v) = ∫ 2η [D⁰(u):D⁰(v) + (b/d) div u div v]  (Prop. 1, η = 1/Re)
    plus M/Δt (§5.2); η a number or its values at the quadrature points of
    ``basis`` (n_el, n_qp), as in the Bagnold scene's η = |D(u)| (§6.1.3)."""
    eta = 2.0 * np.asarray(viscosity, dtype=float)
    d = basis.mesh.dim()
    # D:D = D⁰:D⁰ + (div u)²/d, hence the (b − 1)/d on the divergence
    return _element_gram(basis, [(sym_grad, eta), (div, eta * (bulk - 1.0) / d),
                                 (np.asarray, inverse_dt)])  # np.asarray: the value


def _boundary_force(mesh, basis, name, bc, intorder):
    """∫_{B_N} t·v with t = traction − p_ext n  (the −σ_ext n of eq. 21/23);
    a callable traction is σ_ext(x) of a closed form, giving t = σ_ext n."""
    d = mesh.dim()
    if len(mesh.boundaries[name]) == 0:           # (a rank's cells away from that boundary)
        return np.zeros(basis.N)
    fbasis = FacetBasis(mesh, basis.elem, facets=mesh.boundaries[name], intorder=intorder)
    traction = bc.get("traction", np.zeros(d))
    p = float(bc.get("pressure", 0.0))

    @LinearForm
    def surface_force(v, w):
        if callable(traction):
            sigma = traction(np.asarray(w.x))                  # (d, d, ...)
            t = [sum(sigma[i, j] * w.n[j] for j in range(d)) for i in range(d)]
        else:
            t = np.asarray(traction, dtype=float)
        return sum((t[i] - p * w.n[i]) * v[i] for i in range(d))

    return surface_force.assemble(fbasis)
