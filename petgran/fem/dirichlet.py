"""Dirichlet conditions: the symmetric elimination of the lift u_D* (§4.3.2)."""
import numpy as np
import scipy.sparse as sp


def eliminate(A, H, l, dofs, values, owned=None):
    """Symmetric elimination of the Dirichlet dofs (the lift u_D* of §4.3.2).

    Returns ``A, H, l, k`` with A's Dirichlet rows and columns replaced by
    the identity and l holding the Dirichlet values there (:func:`lifted`),
    so A⁻¹(Hᵀλ + l) is the full velocity; H's Dirichlet columns are removed
    so W = H A⁻¹ Hᵀ stays symmetric, and k = H u_D is the lift's strain rate
    (k of 32b).  ``owned`` (a bool per Dirichlet dof): where this part of a
    sum over ranks puts the identity and the value (the rank owning the
    row); all by default.
    """
    eliminated = eliminated_matrix(A, dofs, owned)
    keep = np.ones(A.shape[0])
    keep[dofs] = 0.0
    columns = H.tocsr(copy=True)
    columns.data *= keep[columns.indices]
    columns.eliminate_zeros()
    return eliminated, columns, lifted(A, l, dofs, values, owned), H @ _lift(A.shape[0], dofs, values)


def eliminated_matrix(A, dofs, owned=None):
    """A with its Dirichlet rows and columns replaced by the identity (where
    ``owned``, as :func:`eliminate`)."""
    n = A.shape[0]
    owned = np.ones(len(dofs), dtype=bool) if owned is None else owned
    keep = np.ones(n)
    keep[dofs] = 0.0
    unit = np.zeros(n)
    unit[dofs[owned]] = 1.0
    eliminated = A.tocsr(copy=True)
    eliminated.data *= keep[eliminated.indices] * np.repeat(keep, np.diff(eliminated.indptr))
    eliminated.eliminate_zeros()
    return (eliminated + sp.diags(unit)).tocsr()


def lifted(A, load, dofs, values, owned=None):
    """The load with the lift eliminated: l − A u_D, and the Dirichlet values
    at the Dirichlet dofs (0 at those this part of a sum over ranks does not
    own): :func:`eliminate`'s, and the time stepper's new load of every step."""
    out = load - A @ _lift(A.shape[0], dofs, values)
    out[dofs] = values if owned is None else np.where(owned, values, 0.0)
    return out


def _lift(n, dofs, values):
    u_d = np.zeros(n)
    u_d[dofs] = values
    return u_d


def eliminate_dirichlet(disc):
    """:func:`eliminate` on the whole discretisation ``disc``."""
    return eliminate(disc.A, disc.H, disc.l, disc.dirichlet_dofs, disc.dirichlet_values)
