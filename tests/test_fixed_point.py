"""The secant warm start of the Cadoux loop (fixed_point.SecantWarmStart)."""
import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

from petgran.solvers.cadoux import SecantWarmStart
from petgran.rheology.law import Law

N_POINTS, SIZE, MU = 5, 3, 0.5


def law():
    return Law(MU, 0.0, np.full(N_POINTS, 0.1), 2.0, MPI.COMM_SELF)


def vec(values):
    return PETSc.Vec().createWithArray(np.array(values, dtype=float).ravel(), comm=PETSc.COMM_SELF)


def test_prediction_is_exact_when_lambda_is_linear_in_the_shift():
    rng = np.random.default_rng(3)
    base = np.zeros((N_POINTS, SIZE))
    base[:, 0] = 10.0                                   # deep inside K: Π_K is the identity
    slope = rng.uniform(-1.0, 1.0, (N_POINTS, SIZE))
    s0, s1 = rng.uniform(0.0, 1.0, (N_POINTS, SIZE)), rng.uniform(0.0, 1.0, (N_POINTS, SIZE))
    lam_of = lambda s: base + slope * s                 # noqa: E731
    predictor = SecantWarmStart(law())
    predictor.record(s0, vec(lam_of(s0)))
    predictor.record(s1, vec(lam_of(s1)))
    s2 = s1 + 0.7 * (s1 - s0)                          # on the secant line
    lam = vec(np.zeros((N_POINTS, SIZE)))
    assert predictor.predict(s2, lam)
    np.testing.assert_allclose(lam.array.reshape(N_POINTS, SIZE), lam_of(s2), rtol=1e-12, atol=1e-12)


def test_prediction_lies_in_the_cone():
    predictor = SecantWarmStart(law())
    lam0, lam1 = np.zeros((N_POINTS, SIZE)), np.zeros((N_POINTS, SIZE))
    lam0[:, 0], lam1[:, 0], lam1[:, 1] = 1.0, 0.2, 0.1     # extrapolation leaves K
    s0, s1 = np.zeros((N_POINTS, SIZE)), np.ones((N_POINTS, SIZE))
    predictor.record(s0, vec(lam0))
    predictor.record(s1, vec(lam1))
    lam = vec(np.zeros((N_POINTS, SIZE)))
    assert predictor.predict(3.0 * s1, lam)
    blocks = lam.array.reshape(N_POINTS, SIZE)
    assert (np.linalg.norm(blocks[:, 1:], axis=1) <= MU * blocks[:, 0] + 1e-12).all()


def test_no_prediction_before_two_pairs_or_after_a_zero_step():
    predictor = SecantWarmStart(law())
    s = np.ones((N_POINTS, SIZE))
    lam = vec(np.full((N_POINTS, SIZE), 7.0))
    assert not predictor.predict(s, lam)
    predictor.record(s, vec(np.ones((N_POINTS, SIZE))))
    predictor.record(s, vec(np.ones((N_POINTS, SIZE))))
    assert not predictor.predict(2.0 * s, lam)
    assert (lam.array == 7.0).all()
