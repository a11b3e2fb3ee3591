"""The first-order characteristics scheme of inertial flows (§5.2).

Daviet & Bertails-Descoubes 2016, §5.2 "Discretization": the total
derivative is approximated along the characteristics,

    ∂u/∂t + (u·∇)u  ~  (u^{k+1} − u^k∘X^k) / Δt,    X^k(x) := x − Δt u^k(x),

which adds to the forms of §4.2

    a(u, v) += (1/Δt) ∫_Ω u·v              (``assembly.discretise(..., inverse_dt)``),
    l(v)    += (1/Δt) ∫_Ω (u^k∘X^k)·v      (``Characteristics.load``),

so that every time step is again the symmetric problem of §4 (and, by
Remark 2, positive definite even when 1/Re = 0).

The load is integrated with the quadrature of the velocity basis: the foot
X_q = x_q − Δt u^k(x_q) of every quadrature point x_q is located in the mesh
and u^k is evaluated there.  All feet are located at once (numpy, no loop
over points): a walk across facets from the element of x_q, or from the
nearest centroid (KD-tree) after a long move, then a KD-tree search among
the nearest centroids for the few the walk does not reach.

Feet outside the domain (through the free surface, the outlet, a wall) take
the velocity at the closest point of the domain: u^k∘X^k := u^k(π(X)), with π
the closest-point projection on the boundary facets of the mesh.  The
boundary velocity is continued constantly along the normal, which is exact
for a uniform field and keeps the load bounded by max |u^k|.

On a rank's part of a distributed mesh, the feet outside its cells are sent
to the other ranks, which evaluate u^k at those in their cells; the feet no
rank holds are outside the domain, and take the velocity at the closest
point of the domain's boundary facets over all the ranks.  The load is then
the serial one: the same feet, the same velocities (up to rounding where a
foot lies on a facet two ranks share).

Velocities: a vector Lagrange basis, ``Basis(mesh, ElementVector(ElementTriP2()),
intorder=4)``, on an affine simplex mesh; dofs in scikit-fem's interleaved
numbering.  Point location is written for any dimension; the projection on
boundary segments makes the scheme 2D.

scikit-fem's own ``mesh.element_finder`` (hence ``basis.probes`` and
``basis.interpolator``) is not used: it tests every point against the union
of the candidate elements of all points (quadratic in the number of points),
retries all elements once a single point is outside, then raises.
"""
import math
import numbers

import numpy as np
from scipy.spatial import cKDTree
from skfem import ElementVector, LinearForm
from skfem.element import ElementH1
from skfem.helpers import dot
from skfem.mapping import MappingAffine

from ..errors import InputError

# Smallest barycentric coordinate still counted as inside an element: points
# on an edge or a vertex belong to one of its elements despite rounding.
ON_ELEMENT = -1e-10

# A foot walks from the element of its quadrature point when it moved by
# at most WALK_DISTANCE element sizes, else from the nearest centroid (the
# KD-tree query is cheaper than long walks); a walk takes at most MAX_WALK steps.
WALK_DISTANCE = 2.0
MAX_WALK = 8

# Nearest centroids (and boundary midpoints) tried first; ×4 while unresolved.
FIRST_CANDIDATES = 4


class Characteristics:
    """The scheme on one velocity basis: set up once, ``load(u, dt)`` per step.

    The mesh is fixed, so the element maps, the search trees and the
    quadrature points are computed here once; only u changes between calls.
    On a rank's part of a distributed mesh: ``boundary_facets``, its facets
    on the domain's boundary (all its boundary facets by default), and
    ``comm``, the ranks' mpi4py communicator.
    """

    def __init__(self, basis, boundary_facets=None, comm=None):
        mesh = basis.mesh
        d = mesh.dim()
        if not (isinstance(basis.elem, ElementVector) and isinstance(basis.elem.elem, ElementH1)
                and basis.elem.dim == d):
            raise InputError("the characteristics scheme needs a vector Lagrange velocity basis "
                             "(ElementVector of an H1 element)")
        if not isinstance(basis.mapping, MappingAffine) or mesh.t.shape[0] != d + 1:
            raise InputError("the characteristics scheme needs a mesh of straight simplices")
        if d != 2:
            raise InputError("the closest-point rule of the characteristics scheme is written "
                             "for 2D meshes (boundary segments)")
        self.basis = basis
        self.dim = d
        self.comm = comm if comm is not None and comm.size > 1 else None
        self._scalar = basis.elem.elem
        self._scalar_count = basis.Nbfun // d
        self._points = np.array(basis.global_coordinates())         # x_q: (d, n_el, n_qp)
        self._quadrature_shape = self._scalar_functions(basis.X)    # φ_i(ξ_q): (n_scalar, n_qp)
        self._form = LinearForm(lambda v, w: dot(w.foot_velocity, v))

        # Affine maps x = p_0 + J ξ on scikit-fem's reference simplex (vertex
        # t[0] at ξ = 0, column j of J is p_{j+1} − p_0), inverted once.
        vertices = mesh.p[:, mesh.t]                                  # (d, d+1, n_el)
        self._origin = vertices[:, 0].T                               # (n_el, d)
        self._inverse_map = np.linalg.inv(np.moveaxis(vertices[:, 1:] - vertices[:, :1], -1, 0))
        # The element across the facet opposite local vertex j of element e
        # (−1 on the boundary): the facet of e that does not hold vertex t[j].
        holds = (mesh.facets[:, mesh.t2f][:, :, None] == mesh.t[None, None]).any(axis=0)
        opposite = mesh.t2f[(~holds).argmax(axis=0), np.arange(mesh.t.shape[1])]
        sides = mesh.f2t[:, opposite]
        self._neighbour = np.where(sides[0] == np.arange(mesh.t.shape[1]), sides[1], sides[0])
        self._quadrature_element = np.repeat(np.arange(mesh.t.shape[1]), self._points.shape[2])
        centroids = vertices.mean(axis=1)
        self._element_tree = cKDTree(centroids.T)
        # Element size: the largest distance from its centroid to a vertex.
        self._element_size = np.linalg.norm(vertices - centroids[:, None], axis=0).max(axis=0)
        # No element holds a point farther than this from its centroid.
        self._element_reach = (1 + 1e-9) * self._element_size.max()

        # Boundary segments a + s (b − a), s ∈ [0, 1], and their elements.
        facets = mesh.boundary_facets() if boundary_facets is None else np.asarray(boundary_facets, dtype=int)
        ends = mesh.p[:, mesh.facets[:, facets]]                      # (d, 2, n_bf)
        self._facet_start = ends[:, 0].T
        self._facet_span = (ends[:, 1] - ends[:, 0]).T
        self._facet_element = mesh.f2t[0, facets]
        self._facet_tree = cKDTree(ends.mean(axis=1).T)
        self._facet_half_length = 0.5 * np.linalg.norm(self._facet_span, axis=1).max(initial=0.0)

    def foot_points(self, u, dt):
        """X_q = x_q − Δt u(x_q) at the quadrature points: shape (d, n_el, n_qp)."""
        dt = _checked_time_step(dt)
        nodal = self._nodal(self._checked_velocity(u))
        return self._points - dt * np.einsum("iq,ice->ceq", self._quadrature_shape, nodal)

    def load(self, u, dt):
        """(1/Δt) ∫_Ω (u∘X)·v for every velocity test function v: shape (n_dofs,)."""
        feet = self.foot_points(u, dt)
        # Short moves (Courant number ≲ 1) walk from the element of x_q.
        moved = np.linalg.norm(feet - self._points, axis=0).ravel()
        start = np.where(moved <= WALK_DISTANCE * self._element_size[self._quadrature_element],
                         self._quadrature_element, -1)
        foot_velocity = self.velocity(u, feet, start).reshape(feet.shape)
        return self._form.assemble(self.basis, foot_velocity=foot_velocity) / dt

    def velocity(self, u, points, start=None):
        """u at points (d, n), those outside the domain by the closest-point rule:
        (d, n).  ``start``: elements near the points, as for ``locate``."""
        u = self._checked_velocity(u)
        points = np.asarray(points, dtype=float).reshape(self.dim, -1)
        element, ref = self.locate(points, start)
        values = np.empty_like(points)
        inside = element >= 0
        values[:, inside] = self._values(u, element[inside], ref[:, inside])
        if self.comm is None:
            values[:, ~inside] = self._boundary_values(u, points[:, ~inside])[1]
        else:
            values[:, ~inside] = self._elsewhere(u, points[:, ~inside])
        return values

    def _boundary_values(self, u, points):
        """(gap, u(π(X))): each point's distance to the closest point of this
        mesh's boundary facets and u there (∞ and 0 without facets)."""
        if not len(self._facet_start):
            return np.full(points.shape[1], np.inf), np.zeros_like(points)
        closest, facet, gap = self.project(points)
        element = self._facet_element[facet]
        # π(X) lies on the facet, hence in its element (barycentric in [0, 1] up to rounding).
        return gap, self._values(u, element, self._reference(closest.T, element).T)

    def _elsewhere(self, u, points):
        """u at points (d, m) outside this rank's cells: from the rank whose
        cells hold each, else (outside the domain) at the closest point of the
        domain's boundary over the ranks (the lowest rank where two are as close)."""
        comm, rank = self.comm, self.comm.rank
        values, found = np.zeros_like(points), np.zeros(points.shape[1], dtype=bool)
        asked = comm.allgather(points)
        answers = []
        for r, theirs in enumerate(asked):
            element, ref = self.locate(theirs) if r != rank and theirs.shape[1] else (np.zeros(0, int), None)
            held = np.flatnonzero(element >= 0)
            answers.append((held, self._values(u, element[held], ref[:, held]) if held.size else None))
        for held, value in comm.alltoall(answers):
            if held.size:
                values[:, held], found[held] = value, True
        missing = np.flatnonzero(~found)
        asked = comm.allgather(points[:, missing])
        best = np.full(missing.size, np.inf)
        for gap, value in comm.alltoall([self._boundary_values(u, theirs) for theirs in asked]):
            closer = gap < best
            best[closer], values[:, missing[closer]] = gap[closer], value[:, closer]
        return values

    def locate(self, points, start=None):
        """The element holding each point (d, n) and its reference coordinates.

        Returns ``element`` (n,), −1 for points outside the mesh, and
        ``ref`` (d, n), NaN outside.  A point on an edge or a vertex gets one
        of the elements sharing it.

        Each point walks from ``start`` (n,), an element near it, or where
        −1 (or no ``start``) from the element of the nearest centroid,
        across the facet opposite its most negative barycentric coordinate.
        Points the walk does not reach (it stops at the boundary) are sought
        among the nearest centroids, whose number grows until the point is
        found or every centroid within reach has been tried (the point is
        then outside): thin or graded elements and non-convex domains are
        handled.
        """
        x = np.asarray(points, dtype=float).reshape(self.dim, -1).T
        element = np.full(len(x), -1)
        ref = np.full((len(x), self.dim), np.nan)
        start = np.full(len(x), -1) if start is None else np.array(start, dtype=int)
        unknown = start < 0
        start[unknown] = self._element_tree.query(x[unknown])[1]    # the nearest centroid
        self._walk(x, np.arange(len(x)), start, element, ref)
        self._search(x, np.flatnonzero(element < 0), element, ref)
        return element, ref.T

    def _walk(self, x, todo, current, element, ref):
        """Walk the points x[todo] from the elements ``current``, at most
        MAX_WALK steps, and fill ``element`` and ``ref`` for those reached
        (a walk also stops at the boundary)."""
        for _ in range(MAX_WALK):
            xi = self._reference(x[todo], current)
            barycentric = np.column_stack([1 - xi.sum(axis=1), xi])    # λ_j of vertex t[j]
            worst = barycentric.argmin(axis=1)
            found = barycentric[np.arange(len(todo)), worst] >= ON_ELEMENT
            element[todo[found]], ref[todo[found]] = current[found], xi[found]
            following = self._neighbour[worst, current]
            going = ~found & (following >= 0)
            todo, current = todo[going], following[going]

    def _search(self, x, todo, element, ref):
        """Seek the points x[todo] among the nearest element centroids."""
        n_elements = len(self._origin)
        k = FIRST_CANDIDATES
        while todo.size:
            k = min(k, n_elements)
            distance, candidate = self._element_tree.query(x[todo], k)
            distance, candidate = distance.reshape(len(todo), k), candidate.reshape(len(todo), k)
            xi = self._reference(x[todo, None], candidate)            # (m, k, d)
            lowest = np.minimum(xi.min(axis=2), 1 - xi.sum(axis=2))   # smallest barycentric coordinate
            best = lowest.argmax(axis=1)
            rows = np.arange(len(todo))
            found = lowest[rows, best] >= ON_ELEMENT
            element[todo[found]] = candidate[rows, best][found]
            ref[todo[found]] = xi[rows, best][found]
            exhausted = (distance[:, -1] > self._element_reach) | (k == n_elements)
            todo, k = todo[~found & ~exhausted], 4 * k

    def project(self, points):
        """The closest boundary point π(X) of each point (d, n) and its facet.

        Returns ``closest`` (d, n), the index (n,) into the boundary facets
        and the distance (n,).  The candidates are the nearest facet midpoints; their number
        grows until no other facet can be closer (its midpoint lies farther
        than the best distance plus half the longest facet).
        """
        x = np.asarray(points, dtype=float).reshape(self.dim, -1).T
        n_facets = len(self._facet_start)
        closest, facet, shortest = np.empty_like(x), np.empty(len(x), dtype=int), np.empty(len(x))
        todo, k = np.arange(len(x)), FIRST_CANDIDATES
        while todo.size:
            k = min(k, n_facets)
            distance, candidate = self._facet_tree.query(x[todo], k)
            distance, candidate = distance.reshape(len(todo), k), candidate.reshape(len(todo), k)
            start, span = self._facet_start[candidate], self._facet_span[candidate]    # (m, k, d)
            s = np.clip(np.einsum("mki,mki->mk", x[todo, None] - start, span)
                        / np.einsum("mki,mki->mk", span, span), 0, 1)
            nearest = start + s[..., None] * span
            gap = np.linalg.norm(x[todo, None] - nearest, axis=2)
            best = gap.argmin(axis=1)
            rows = np.arange(len(todo))
            closest[todo], facet[todo], shortest[todo] = nearest[rows, best], candidate[rows, best], gap[rows, best]
            certain = (distance[:, -1] - self._facet_half_length >= gap[rows, best]) | (k == n_facets)
            todo, k = todo[~certain], 4 * k
        return closest.T, facet, shortest

    def _reference(self, x, element):
        """ξ = J^{-1} (x − p_0) of points x (..., d) in elements of the same leading shape."""
        return np.einsum("...ij,...j->...i", self._inverse_map[element], x - self._origin[element])

    def _scalar_functions(self, ref):
        """φ_i(ξ) of the scalar Lagrange element at reference points (d, n): (n_scalar, n)."""
        return np.array([self._scalar.lbasis(ref, i)[0] for i in range(self._scalar_count)])

    def _nodal(self, u):
        """u by element (n_scalar, d, n_el): vector function i·d + c of ElementVector is φ_i e_c."""
        return u[self.basis.element_dofs].reshape(self._scalar_count, self.dim, -1)

    def _values(self, u, element, ref):
        """u(x) = Σ_i φ_i(ξ) u_i at the points of reference coordinates ref (d, n) in element (n,)."""
        return np.einsum("in,icn->cn", self._scalar_functions(ref), self._nodal(u)[:, :, element])

    def _checked_velocity(self, u):
        u = np.asarray(u, dtype=float)
        if u.shape != (self.basis.N,):
            raise InputError(f"the velocity has shape {u.shape}, but the velocity basis has "
                             f"{self.basis.N} dofs")
        if not np.isfinite(u).all():
            raise InputError("the velocity has non-finite values")
        return u


def _checked_time_step(dt):
    if isinstance(dt, bool) or not isinstance(dt, numbers.Real) or not (math.isfinite(dt) and dt > 0):
        raise InputError(f"the time step of the characteristics scheme must be a positive number, got {dt!r}")
    return float(dt)

