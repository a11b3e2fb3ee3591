"""Dirichlet conditions: the symmetric elimination of the lift u_D* (§4.3.2)."""
import numpy as np
import scipy.sparse as sp


def eliminate(A, H, l, dofs, values, owned=None):
    """Symmetric elimination of the Dirichlet dofs (the lift u_D* of §4.3.2).

    Returns ``A, H, l, k`` with A's Dirichlet rows and columns replaced by
    the identity and l holding the Dirichlet values there, so A⁻¹(Hᵀλ + l)
    is the full velocity; H's Dirichlet columns are removed so W = H A⁻¹ Hᵀ
    stays symmetric, and k = H u_D is the lift's strain rate (k of 32b).
    ``owned`` (a bool per Dirichlet dof): where this part of a sum over ranks
    puts the identity and the value (the rank owning the row); all by default.
    """
    n = A.shape[0]
    owned = np.ones(len(dofs), dtype=bool) if owned is None else owned
    u_d = np.zeros(n)
    u_d[dofs] = values
    keep = np.ones(n)
    keep[dofs] = 0.0
    unit = np.zeros(n)
    unit[dofs[owned]] = 1.0
    eliminated = A.tocsr(copy=True)
    eliminated.data *= keep[eliminated.indices] * np.repeat(keep, np.diff(eliminated.indptr))
    eliminated.eliminate_zeros()
    eliminated = (eliminated + sp.diags(unit)).tocsr()
    lifted = l - A @ u_d
    lifted[dofs] = np.where(owned, values, 0.0)
    columns = H.tocsr(copy=True)
    columns.data *= keep[columns.indices]
    columns.eliminate_zeros()
    return eliminated, columns, lifted, H @ u_d


def eliminate_dirichlet(disc):
    """:func:`eliminate` on the whole discretisation ``disc``."""
    return eliminate(disc.A, disc.H, disc.l, disc.dirichlet_dofs, disc.dirichlet_values)


def lifted_load(disc, load, u_d=None):
    """A load vector with the lift eliminated as :func:`eliminate_dirichlet`
    does it: l − A u_D, and the Dirichlet values at the Dirichlet dofs (the
    time stepper's new load of every step)."""
    dofs, values = disc.dirichlet_dofs, disc.dirichlet_values
    if u_d is None:
        u_d = np.zeros(disc.A.shape[0])
        u_d[dofs] = values
    lifted = load - disc.A @ u_d
    lifted[dofs] = values
    return lifted
