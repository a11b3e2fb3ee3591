"""Anderson mixing of the shift (anderson.py) on a linear fixed point
s = Ms + b, where its behaviour is known: it beats relaxation, and its
Tikhonov regularisation moves it continuously back to relaxation."""
import numpy as np
from mpi4py import MPI

from petgran.solvers.anderson import ADMMAnderson, Anderson

RNG = np.random.default_rng(3)
Q = np.linalg.qr(RNG.standard_normal((30, 30)))[0]
M = Q @ np.diag(np.linspace(-0.9, 0.9, 30)) @ Q.T        # symmetric, spectral radius 0.9
S_STAR = 1.0 + RNG.random((30, 1))                          # a positive fixed point (shifts are norms)
B = S_STAR - M @ S_STAR


def iterate(depth, regularisation=0.0, steps=2000, tol=1e-10):
    """Shifts s_1, s_2, … until ‖s − s*‖ < tol (or steps of them)."""
    mixing = Anderson(depth, 0.5, MPI.COMM_SELF, regularisation)
    s, path = S_STAR + 0.1 * RNG.standard_normal((30, 1)), []
    for _ in range(steps):
        s = mixing.update(s, M @ s + B)
        path.append(s)
        if np.linalg.norm(s - S_STAR) < tol:
            break
    return path


def test_anderson_converges_in_fewer_iterations_than_relaxation():
    anderson, relaxed = iterate(5), iterate(0)         # 79 and 374 shifts
    assert np.linalg.norm(anderson[-1] - S_STAR) < 1e-10 and np.linalg.norm(relaxed[-1] - S_STAR) < 1e-10
    assert len(anderson) < len(relaxed) / 3


def test_a_large_regularisation_gives_back_the_relaxed_update():
    rng_state = RNG.bit_generator.state
    relaxed = iterate(0, steps=20)
    RNG.bit_generator.state = rng_state                    # the same start
    regularised = iterate(5, regularisation=1e12, steps=20)
    assert np.allclose(regularised, relaxed, rtol=0, atol=1e-9)


def test_regularisation_shrinks_the_extrapolation():
    """The step's distance from the relaxed update falls as ρ grows."""
    def gap(rho):
        mixing = Anderson(5, 0.5, MPI.COMM_SELF, rho)
        s = S_STAR + 0.1 * np.cos(np.arange(30))[:, None]
        for _ in range(4):
            s = mixing.update(s, M @ s + B)
        relaxed = s + 0.5 * (M @ s + B - s)
        return np.linalg.norm(mixing.update(s, M @ s + B) - relaxed)
    gaps = [gap(rho) for rho in (0.0, 1e-3, 1e-1, 10.0)]
    assert all(a > b for a, b in zip(gaps, gaps[1:])), gaps


def iterate_admm(depth, steps=2000, tol=1e-10):
    """ADMMAnderson on the same map, its state split in halves (u, Wλ) as
    the ADMM's, in a diagonal metric: the iterates until ‖x − s*‖ < tol."""
    rng = np.random.default_rng(4)                # the same start for every depth
    xi = 0.5 + rng.random(15)
    x = (S_STAR + 0.1 * rng.standard_normal((30, 1))).ravel()
    mixing = ADMMAnderson(depth, xi, x[:15], x[15:], MPI.COMM_SELF) if depth else None
    path = []
    for _ in range(steps):
        image = M @ x + B.ravel()
        w_part = image[15:].copy()
        x = np.concatenate([mixing.update(image[:15], w_part), w_part]) if mixing else image
        path.append(x)
        if np.linalg.norm(x - S_STAR.ravel()) < tol:
            break
    return path


def test_admm_anderson_accelerates_the_plain_iteration():
    """Type-II Anderson on a linear map is GMRES-like: far fewer steps than
    x ← G(x) (memory 0: no mixing, as inner.py does), with the mixed
    Wλ half written back in place."""
    mixed, plain = iterate_admm(5), iterate_admm(0)       # 64 and 197 steps
    assert np.linalg.norm(mixed[-1] - S_STAR.ravel()) < 1e-10
    assert np.linalg.norm(plain[-1] - S_STAR.ravel()) < 1e-10
    assert len(mixed) < len(plain) / 2
