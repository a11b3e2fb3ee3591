"""The velocity/stress element pairs of §6.1.2 and what depends on the dimension.

Every 2D assumption of the discretisation lives here, looked up by the mesh
dimension d: the reference cell, the scalar Lagrange elements, the names of
the velocity components in a case file and the cell type of the output.
Only triangles (d = 2) have elements today; a tetrahedral entry is the room
for 3D.
"""
from dataclasses import dataclass

from skfem import ElementTriP1, ElementTriP2, ElementTriP3, ElementTriP4
from skfem.refdom import RefTri

from ..errors import InputError

LAGRANGE = {2: {1: ElementTriP1, 2: ElementTriP2, 3: ElementTriP3, 4: ElementTriP4}}
REFERENCE_CELL = {2: RefTri}
CELL_TYPE = {2: "triangle"}               # meshio's name of the cell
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
    return LAGRANGE[d][order]()


def reference_cell(d):
    _supported(d)
    return REFERENCE_CELL[d]


def cell_type(d):
    _supported(d)
    return CELL_TYPE[d]


def velocity_components(d):
    """The case-file names of the d velocity components: ux, uy (, uz)."""
    return VELOCITY_COMPONENTS[:d]
