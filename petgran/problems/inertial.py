"""Inertial flows (§5): the characteristics time stepper over one creeping problem.

Every step solves the problem of §4 with a(u, v) += (1/Δt)∫u·v and
l(v) += (1/Δt)∫(u^k∘X^k)·v, X^k(x) = x − Δt u^k(x) (§5.2,
:mod:`..fem.characteristics`).  Δt is fixed, so A, its factorisation and the
Delassus operator are set up once (:class:`.creeping.CreepingProblem`,
with a second factorisation of A + Hᵀ(Ξ/σ)H for ADMM's λ-step); a step
changes the load (and, with μ(I), the law) and starts from the previous
step's λ.  The mesh is distributed as a creeping run's
(:func:`.creeping.distribute_case`): each rank integrates the load over its
cells, the feet that leave them evaluated by the ranks holding them.  μ(I)
(§6.2.2, :mod:`..rheology.mu_of_i`) is evaluated explicitly at the
constraint points from the previous step's γ and λ.

The discharge rate is the flux out through the ``outlet`` boundary,
∫ u·n ds; on a half-silo (a mesh with a symmetry ``axis``) it is doubled:
Q̃, the paper's dimensionless rate of the whole silo (Q = √g L^{3/2} Q̃).
"""
import time
from dataclasses import dataclass

import numpy as np
from petsc4py import PETSc

from .. import options
from ..fem import dirichlet, postprocess
from ..errors import InputError
from ..fem.characteristics import Characteristics
from ..rheology.mu_of_i import MuOfI
from .creeping import CreepingProblem, distribute_case

# A step starts from the previous step's λ: the secant prediction of the Cadoux loop
# blew up there (silo D = 1, step 34: FB 2e-2 to 3e6 in ten iterations); the folded
# ADMM's λ-step goes through B = A + Hᵀ(Ξ/σ)H, at σ = 1.5 in the step's metric
# (bench/README.md: 22 products per step against 0.3's 83 and APGD's 334)
STEP_DEFAULTS = {"petgran_warm_start": "previous", "petgran_inner_admm_penalty": "1.5",
                 "petgran_inner_method": "admm"}
STEP_COLUMNS = ("step", "time", "discharge", "delassus_products", "fixed_point_iterations", "residual",
                "seconds")


@dataclass
class State:
    step: int
    time: float
    velocity: np.ndarray     # dof vector of this rank's discretisation (scikit-fem numbering)
    stress: np.ndarray       # (n_Q, s) λ at its constraint points
    strain: np.ndarray       # (n_Q, s) γ


class InertialProblem:
    """The time stepper of a case with a ``[time]`` table: set up once, :meth:`step` many times."""

    def __init__(self, case, comm=None):
        self.comm = comm or PETSc.COMM_WORLD
        self.dt = case["time"]["dt"]
        self.mu_i = MuOfI(**case["mu_i"]) if "mu_i" in case else None
        rheology = dict(case["rheology"])
        if self.mu_i:
            rheology["mu"] = self.mu_i.mu_s     # the law's kind at set-up; μ(I) from the first step
        if len(case["forcing"]["gravity"]) != 2:
            raise InputError("inertial runs ([time]) are 2D: the characteristics project feet on boundary segments "
                             "(fem/characteristics.py), this case is 3D")
        start = time.perf_counter()
        self.disc, self.numbering, self.system = distribute_case(case, self.comm, inverse_dt=1.0 / self.dt)
        disc, numbering = self.disc, self.numbering
        self.characteristics = Characteristics(disc.basis, numbering.domain_facets, self.comm.tompi4py())
        summed = numbering.assemble_vector("points", disc.point_weights)
        self.weights = numbering.local_values(summed, "points")     # (a vertex's: over its ranks)
        summed.destroy()
        boundaries = disc.mesh.boundaries or {}
        self.outlet = postprocess.flux_functional(disc, "outlet") if "outlet" in boundaries else None
        self.mirror = 2.0 if "axis" in boundaries else 1.0
        self.assembly_seconds = time.perf_counter() - start
        with options.inserted(STEP_DEFAULTS):
            self.problem = CreepingProblem(disc, self.system, rheology, self.comm,
                                           scale=self._stress_scale(rheology), stiffened=True, numbering=numbering)

    def _stress_scale(self, rheology):
        """η_q = 2/Re + |e_q|/Δt, the viscous and inertial stress of a unit
        strain rate over the point's cell (|e_q|: its area; for continuous
        stresses the point's lumped area): the law's residuals are then in
        the metric of the step's operator, where 2/Re alone (0.02 at Re = 100)
        let a FB tolerance of 1e-2 pass strain-rate errors of 0.5
        (bench/README.md)."""
        disc = self.disc
        if disc.point_elements is not None:
            cell = disc.basis.dx.sum(axis=1)[disc.point_elements]        # the cells' areas
        else:
            cell = self.weights
        return 2.0 / rheology["re"] + cell / self.dt

    def initial_state(self):
        """At rest, unstressed, at t = 0."""
        s = self.disc.stress_size
        n_q = self.disc.n_points
        return State(0, 0.0, np.zeros(self.disc.basis.N), np.zeros((n_q, s)), np.zeros((n_q, s)))

    def discharge(self, velocity):
        """Q̃ = mirror · ∫_outlet u·n ds over the ranks (NaN without an outlet)."""
        if self.outlet is None:
            return float("nan")
        return self.mirror * self.numbering.reduce(float(self.outlet @ velocity), "sum")

    def step(self, state):
        """One step from ``state``: the next state and the solve's statistics
        (ConvergenceError if the step's solve does not converge)."""
        disc = self.disc
        own = dirichlet.lifted(disc.A, disc.l + self.characteristics.load(state.velocity, self.dt),
                               *self.system.dirichlet)
        load = self.numbering.assemble_vector("velocity", own)        # summed over the ranks' cells
        if self.mu_i:
            self.problem.set_friction(self.mu_i.at_points(state.strain, state.stress, self.weights))
        try:
            velocity, stress, strain, stats = self.problem.solve(l=load, lam0=state.stress)
        finally:
            load.destroy()
        return State(state.step + 1, (state.step + 1) * self.dt, velocity, stress, strain), stats

    def destroy(self):
        self.problem.destroy()
        self.system.destroy()


def window_means(times, rates, window):
    """The mean discharge rate over the last ``window`` of time and over the
    window before it (None while the run is shorter than two windows)."""
    times, rates = np.asarray(times), np.asarray(rates)
    if not len(times) or times[-1] < 2 * window - 1e-9:
        return None
    last = times > times[-1] - window + 1e-9
    before = (times > times[-1] - 2 * window + 1e-9) & ~last
    return rates[last].mean(), rates[before].mean()


def steady(times, rates, window, tol):
    """Whether the discharge rate is steady: its mean over the last ``window``
    of time differs from the mean over the window before by at most tol
    (relative).  Means, because the rate of a discharging silo fluctuates
    from step to step (bench/README.md)."""
    means = window_means(times, rates, window)
    return means is not None and abs(means[0] - means[1]) <= tol * abs(means[0])
