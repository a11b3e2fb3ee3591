"""Dirichlet conditions: the symmetric elimination of the lift u_D* (§4.3.2)."""
import numpy as np
import scipy.sparse as sp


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
    l = lifted_load(disc, disc.l, u_d)
    H.data *= keep[H.indices]
    H.eliminate_zeros()
    k = disc.H @ u_d
    return A, H, l, k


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
