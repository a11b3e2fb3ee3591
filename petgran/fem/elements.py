"""The velocity/stress element pairs of §6.1.2 and what depends on the dimension.

Every assumption of the discretisation on the dimension lives here, looked
up by the mesh dimension d: the reference cell, the scalar Lagrange
elements, the names of the velocity components in a case file and the cell
type of the output.  Triangles (d = 2) have P1-P4; tetrahedra (d = 3) have
scikit-fem's P1 and P2, so the pairs P1-P1, P2-P1 and P2-P1d.
"""
from dataclasses import dataclass

from skfem import ElementTetP1, ElementTetP2, ElementTriP1, ElementTriP2, ElementTriP3, ElementTriP4
from skfem.refdom import RefTet, RefTri

from ..errors import InputError

LAGRANGE = {2: {1: ElementTriP1, 2: ElementTriP2, 3: ElementTriP3, 4: ElementTriP4},
            3: {1: ElementTetP1, 2: ElementTetP2}}
REFERENCE_CELL = {2: RefTri, 3: RefTet}
VELOCITY_COMPONENTS = ("ux", "uy", "uz")  # Dirichlet keys of a [boundary.NAME] table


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


def _supported(d):
    if d not in LAGRANGE:
        raise InputError(f"no elements for meshes of dimension {d} (petgran has {', '.join(map(str, LAGRANGE))}D)")


def lagrange(d, order):
    """The scalar Lagrange element of degree ``order`` on the simplex of dimension d."""
    _supported(d)
    if order not in LAGRANGE[d]:
        pairs = [name for name, pair in ELEMENT_PAIRS.items() if pair.velocity_order in LAGRANGE[d]
                 and pair.stress_order in LAGRANGE[d]]
        raise InputError(f"no P{order} elements in {d}D (pairs available in {d}D: {', '.join(pairs)})")
    return LAGRANGE[d][order]()


def reference_cell(d):
    _supported(d)
    return REFERENCE_CELL[d]


def velocity_components(d):
    """The case-file names of the d velocity components: ux, uy (, uz)."""
    return VELOCITY_COMPONENTS[:d]
