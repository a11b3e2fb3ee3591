"""The creeping problem (§4): one set-up, many solves.

:class:`CreepingProblem` takes the assembled system (A, H, l, k) of a
discretisation and sets up once what every solve shares: the numbering of
the unknowns over the ranks, the PETSc A and H, the velocity solver
(its factorisation), the Delassus operator W = H A⁻¹ Hᵀ, the law at the
owned constraint points and the inner solver.  :meth:`CreepingProblem.solve`
then solves the dual problem (36) for a load l, a lift k and a starting λ,
and recovers the velocity u = A⁻¹(Hᵀλ + l) (35a).  The time stepper calls it
once per step with a new l; :func:`solve_creeping` is the one-solve driver
of a case.
"""
import time
from dataclasses import dataclass, field
from functools import partial

import numpy as np
from petsc4py import PETSc

from .. import meshes, options
from ..errors import ConvergenceError, InputError
from ..fem import assembly, dirichlet, reference
from ..linalg.delassus import delassus_operator, pc_name, solve, stiffened_delassus, velocity_solver
from ..linalg.numbering import Numbering
from ..linalg.partition import distribute
from ..rheology import kernels
from ..rheology.law import Law
from ..solvers.cadoux import CadouxSolver, FOLD_HISTORY_COLUMNS, StoppingTest, labelled
from ..solvers.inner import inner_solver
from ..solvers.interior_point import solve_primal
from ..solvers.primal_dual import PrimalDualSolver, accepts

SOLVERS = ("auto", "projected_gradient", "primal_dual", "interior_point")
SOLVER = options.declare("petgran_", "solver", str, SOLVERS[0], "creeping-flow solver: auto (projected_gradient, "
                         "handed over to primal_dual where it stops above the tolerance or spends "
                         "-petgran_auto_products), the dual Cadoux fixed point with the TAO inner solver, "
                         "petgran's primal-dual interior point on (u, lambda), or the primal SOCP (Alg. 3) with "
                         "Clarabel", SOLVERS)
# Measured (bench/primal_dual/auto.md, mesh4.md): the interior point's whole solve takes the time of 590-1380
# Delassus products on the silo's Meshes 1-4; every shipped case converges by the first-order path within 1100
HANDOVER = options.declare("petgran_", "auto_products", int, 2000, "auto: Delassus products after which a "
                           "first-order solve still above the tolerance is handed over to the primal-dual "
                           "interior point (0: only where it stagnates); if that fails, the first-order path "
                           "resumes from where it stopped")


def how_it_stopped(budget_spent):
    """auto's first-order attempt, in the words of the hand-over's messages."""
    return "spent -petgran_auto_products" if budget_spent else "stopped"


@dataclass
class CreepingSolution:
    disc: assembly.Discretisation
    velocity: np.ndarray      # dof vector of disc (scikit-fem numbering)
    stress: np.ndarray        # (n_Q, s) λ at the constraint points of disc
    strain: np.ndarray        # (n_Q, s) γ (weighted strain rate)
    statistics: dict
    timings: dict
    numbering: Numbering      # of this rank's part of the mesh, disc
    cell_fields: dict = field(default_factory=dict)   # written beside stress and pressure


def stress_scale(rheology):
    """η_r = 2/Re, the viscous stress of a unit strain rate (rheology.law)."""
    return 2.0 / rheology["re"]


def boundary_data(case):
    """The case's boundary tables with ``traction = "reference"`` replaced by
    σ_ext(x) of its closed form (what :func:`assembly.discretise` takes)."""
    return {name: {**bc, "traction": reference.reference_stress(case)} if bc.get("traction") == "reference" else bc
            for name, bc in case["boundary"].items()}


def build_mesh(case):
    """The case's mesh, its report's boundaries checked."""
    mesh = meshes.build(case["mesh"])
    known = mesh.boundaries or {}
    for name in sum(case.get("report", {}).values(), []):
        if name not in known:
            raise InputError(f"report: boundary {name!r} is not on the mesh (mesh boundaries: "
                             f"{', '.join(sorted(known)) or 'none'})")
    return mesh


def discretise_on(mesh, case, inverse_dt=0.0):
    """The discretisation of ``case`` on ``mesh`` (a rank's part, or a whole mesh)."""
    rheo = case["rheology"]
    return assembly.discretise(mesh, case["discretisation"]["element"], re=rheo["re"], bulk=rheo["bulk"],
                               gravity=case["forcing"]["gravity"], boundaries=boundary_data(case),
                               inverse_dt=inverse_dt)


@dataclass
class DistributedSystem:
    """The system (A, H, l, k) of (35) as PETSc objects, summed over the
    ranks' discretisations, the Dirichlet values eliminated as
    :func:`.dirichlet.eliminate_dirichlet` does; the weights of the owned
    points; this rank's Dirichlet dofs, values and which it owns (a new
    load's lift, :func:`.dirichlet.lifted`)."""
    A: PETSc.Mat
    H: PETSc.Mat
    l: PETSc.Vec
    k: PETSc.Vec
    weights: np.ndarray
    dirichlet: tuple
    ghosts: np.ndarray           # global indices of this rank's velocity dofs another rank owns

    def destroy(self):
        for obj in (self.A, self.H, self.l, self.k):
            obj.destroy()


def _dirichlet(numbering, disc):
    """The Dirichlet dofs of this rank's discretisation, its own and those a
    neighbour's boundary facets fix, with their values (where boundaries meet
    the first in the case sets the value, whichever ranks hold them), and
    whether this rank owns each."""
    rows, place, values = numbering.to_owners("velocity", numbering.velocity[disc.dirichlet_dofs],
                                              disc.dirichlet_boundary, disc.dirichlet_values)
    order = np.lexsort((place, rows))
    rows, values = rows[order], values[order]
    first = np.ones(len(rows), dtype=bool)
    first[1:] = rows[1:] != rows[:-1]
    fixed, u_d = numbering.assemble_vector("velocity"), numbering.assemble_vector("velocity")
    for vec, entries in ((fixed, np.ones(first.sum())), (u_d, values[first])):
        vec.setValues(rows[first].astype(PETSc.IntType), entries)
        vec.assemble()
    local_fixed, local_values = numbering.local_values(fixed, "velocity"), numbering.local_values(u_d, "velocity")
    fixed.destroy(), u_d.destroy()
    dofs = np.flatnonzero(local_fixed > 0)
    return dofs, local_values[dofs], numbering.owned("velocity")[dofs]


def distribute_case(case, comm=None, timings=None, inverse_dt=0.0):
    """This rank's discretisation of its cells (the mesh built on rank 0 and
    distributed, :mod:`..linalg.partition`), its global numbering and the
    distributed system with the Dirichlet values eliminated; ``timings``
    (a dict) receives the seconds of each stage; ``inverse_dt``: a time
    step's mass term in A (:func:`.assembly.discretise`)."""
    comm = comm or PETSc.COMM_WORLD
    mpi = comm.tompi4py()
    timings = {} if timings is None else timings
    clock = [time.perf_counter()]

    def stage(name):
        now = time.perf_counter()
        timings[name] = now - clock[0]
        clock[0] = now

    mesh, refused = None, None
    if comm.getRank() == 0:
        try:
            mesh = build_mesh(case)
        except InputError as err:
            refused = str(err)
    refused = mpi.bcast(refused)
    if refused:
        raise InputError(refused)
    stage("mesh")
    dmesh = distribute(mesh, comm)
    del mesh                                         # no rank holds the whole mesh from here on
    stage("distribution")
    try:
        disc = discretise_on(dmesh.mesh, case, inverse_dt)
        stage("cells")
        numbering = Numbering.build(dmesh, disc)
    finally:
        dmesh.destroy()
    fixed = _dirichlet(numbering, disc)
    A, H, l, k = dirichlet.eliminate(disc.A, disc.H, disc.l, *fixed)
    A, H = numbering.matrix(A, "velocity", "velocity"), numbering.matrix(H, "stress", "velocity")
    l, k = numbering.assemble_vector("velocity", l), numbering.assemble_vector("stress", k)
    weights = numbering.assemble_vector("points", disc.point_weights)   # (a vertex's: over its ranks)
    owned_weights = weights.array.copy()
    weights.destroy()
    stage("system")
    ghosts = numbering.velocity[~numbering.velocity_owned]
    return disc, numbering, DistributedSystem(A, H, l, k, owned_weights, fixed, ghosts)


class CreepingProblem:
    """The solver of ``-petgran_solver`` set up once on the
    :class:`DistributedSystem` (A, H, l, k) of this rank's ``disc`` and its
    ``numbering`` (:func:`distribute_case`); :meth:`solve` many times.
    ``auto`` (the default) is the first-order path; a solve of it that stops
    above the tolerance (stagnation or budget) or spends -petgran_auto_products
    there is done again by the primal-dual interior point, set up at the
    first such solve, where that takes the law: the first-order path wins
    where it converges within them, the interior point where it stagnates
    or crawls (tight tolerances, nearly rigid flows, Bingham:
    bench/primal_dual).
    ``scale``: the stress of a unit strain rate per constraint point of disc
    (η_r = 2/Re by default), the metric in which the law's residuals are
    measured.  ``stiffened``: where WΞW ≠ W, ADMM's λ-step through a second
    factorisation, of A + Hᵀ(Ξ/σ)H (the inertial steps); else no ADMM there."""

    def __init__(self, disc, system, rheology, comm=None, *, numbering, scale=None, stiffened=False):
        self.comm = comm or PETSc.COMM_WORLD
        self.disc, self.system = disc, system
        start = time.perf_counter()
        self.kind = options.read(SOLVER)
        scale = stress_scale(rheology) if scale is None else np.asarray(scale, dtype=float)
        if self.kind == "interior_point":
            if self.comm.getSize() > 1:
                raise InputError("the interior-point baseline (Clarabel) runs on one rank only")
            self.order = numbering.indices("velocity"), numbering.indices("stress")
            self.A_whole, self.H_whole = _whole(system.A, self.order[0], self.order[0]), \
                _whole(system.H, *self.order[::-1])
            self.law = Law(rheology["mu"], rheology["bi"], disc.point_weights, scale, PETSc.COMM_SELF)
            self.test = StoppingTest(self.law.fb_defined)
            self.rheology = rheology
            self.setup_products = self.setup_ksp_iterations = 0
        elif self.kind == "primal_dual":
            self._distribute(disc, system, rheology, scale, numbering)
            self.test = StoppingTest(self.law.fb_defined)
            self.primal_dual = PrimalDualSolver(self.A, self.H, self.law, self.test, disc.stress_size)
            self.setup_products = self.setup_ksp_iterations = 0
        else:
            self.primal_dual = None          # auto: set up at the first hand-over
            self.handover = options.read(HANDOVER) if self.kind == "auto" else 0
            if self.handover < 0:
                raise InputError(f"-petgran_auto_products must be >= 0, got {self.handover}")
            self._distribute(disc, system, rheology, scale, numbering)
            coordinates = partial(dof_coordinates, disc, numbering)    # (for an AMG only)
            self.ksp = velocity_solver(self.A, coordinates, system.ghosts)
            self.W, self.delassus = delassus_operator(self.H, self.ksp)
            self.tao, self.inner = inner_solver(self.W, self.law, self.comm, fold=False,
                                                stiffened=partial(stiffened_delassus, self.A, self.H,
                                                                  coordinates, system.ghosts)
                                                if stiffened else None)
            self.cadoux = CadouxSolver(self.W, self.law, self.tao, self.inner,
                                       self.numbering.vector(self._no_stress(), "stress"))
            self.test = self.cadoux.test
            self.setup_products, self.setup_ksp_iterations = self._counts()
        self.setup_seconds = time.perf_counter() - start

    def _distribute(self, disc, system, rheology, scale, numbering):
        """The numbering, the PETSc A and H and the law at the owned points."""
        self.numbering, self.A, self.H = numbering, system.A, system.H
        self.law = Law(rheology["mu"], rheology["bi"], system.weights,
                       numbering.local_points(scale) if np.ndim(scale) else scale, self.comm)

    def _counts(self):
        """Delassus products and their KSP iterations so far: W's and those
        of ADMM's stiffened operator V (one V product costs one W product)."""
        counters = [self.delassus] + ([self.inner.V_context] if self.inner.V_context else [])
        return sum(c.products for c in counters), sum(c.ksp_iterations for c in counters)

    def set_friction(self, mu):
        """μ per constraint point of disc (scikit-fem order): a new law, the same A."""
        self.law.set_friction(mu if self.kind == "interior_point" else self.numbering.local_points(mu))

    def solve(self, l=None, k=None, lam0=None):
        """Solve for the load l and lift k (distributed Vecs, the system's own
        by default) from λ0 (disc's points, (n_Q, s) or flat; zero by default).
        Returns (velocity, λ, γ, statistics), the arrays in disc's numbering;
        the statistics count this solve's Delassus products and velocity solves."""
        l = self.system.l if l is None else l
        k = self.system.k if k is None else k
        if self.kind == "interior_point":
            return self._interior_point(l, k)
        if self.kind == "primal_dual":
            return self._primal_dual(l, k)
        if self.kind == "auto":
            return self._auto(l, k, lam0)
        return self._first_order(l, k, lam0)

    def _auto(self, l, k, lam0):
        """The first-order path, and the interior point where it stops above
        the tolerance (stagnation, its budget, or -petgran_auto_products spent);
        where the interior point fails after the products were spent, the
        first-order path again from where it stopped.  The statistics of the
        solve that converged, with the first-order attempt's under
        ``handed_over`` (and the interior point's failure under
        ``primal_dual_failure``)."""
        start, (products, ksp_before) = time.perf_counter(), self._counts()
        takes = accepts(self.law)             # whether the interior point takes this law (a reduction)
        budget = (lambda: self._counts()[0] - products >= self.handover) if self.handover and takes else None
        try:
            return self._first_order(l, k, lam0, budget)
        except ConvergenceError as first:
            if first.residual is None or not takes:   # a failed velocity solve, or a law it refuses
                raise
            attempt = first
        spent = {"solver": "projected_gradient", "residual": attempt.residual,
                 "fixed_point_iterations": attempt.iterations, "budget_spent": attempt.spent,
                 "delassus_products": self._counts()[0] - products,
                 "ksp_iterations": self._counts()[1] - ksp_before, "seconds": time.perf_counter() - start}
        stopped = (f"the first-order solver {how_it_stopped(attempt.spent)} at {self.test.kind} residual "
                   f"{attempt.residual:.3e} after {attempt.iterations} fixed-point iterations")
        if self.primal_dual is None:
            self.primal_dual = PrimalDualSolver(self.A, self.H, self.law, self.test, self.disc.stress_size)
        try:
            velocity, stress, strain, statistics = self._primal_dual(l, k)
        except ConvergenceError as then:
            handed = (f"{stopped}; handed over to the primal-dual interior point ({self.primal_dual.form} form): "
                      f"{then}")
            if not attempt.spent:
                raise ConvergenceError(handed) from None
            try:                                  # the first-order path was converging: it goes on
                velocity, stress, strain, statistics = self._first_order(l, k, attempt.stress)
            except ConvergenceError as last:
                raise ConvergenceError(f"{handed}; resumed, the first-order solver: {last}") from None
            statistics.update(primal_dual_failure=str(then))
        statistics.update(handed_over=spent, delassus_products=statistics["delassus_products"] +
                          spent["delassus_products"], seconds=time.perf_counter() - start)
        return velocity, stress, strain, statistics

    def _first_order(self, l, k, lam0, budget=None):
        numbering = self.numbering
        start = time.perf_counter()
        products, ksp_before = self._counts()
        l_p, k_p = l.copy(), k.copy()
        u = self.A.createVecs()[0]
        ksp_its = solve(self.ksp, l_p, u)            # w = H A⁻¹ l + k  (36)
        w = k_p.duplicate()
        self.H.mult(u, w)
        w.axpy(1.0, k_p)
        lam = numbering.vector(self._no_stress() if lam0 is None else np.ravel(lam0), "stress")
        try:
            try:
                stats, gamma = self.cadoux.solve(w, lam, budget)
            except ConvergenceError as error:
                if budget is not None:            # auto resumes from it where the budget was spent
                    error.stress = numbering.local_values(lam, "stress")
                raise
            rhs = l_p.duplicate()
            self.H.multTranspose(lam, rhs)
            rhs.axpy(1.0, l_p)
            ksp_its += solve(self.ksp, rhs, u)      # u = A⁻¹(Hᵀλ + l)  (35a)
            s = self.disc.stress_size
            velocity = numbering.local_values(u, "velocity")
            stress = numbering.local_values(lam, "stress").reshape(-1, s)
            strain = numbering.local_values(gamma, "stress").reshape(-1, s)
            statistics = self._statistics(stats, lam, gamma)
            rhs.destroy(), gamma.destroy()
        finally:
            for vec in (l_p, k_p, u, w, lam):
                vec.destroy()
        inner, ksp = self.inner, self.ksp
        statistics.update(solver="projected_gradient", inner_method=inner.method,
                          inner_fold_method=inner.fold_method if inner.fold_iterations is not None else None,
                          inner_fold_iterations=inner.fold_iterations, inner_fold_reason=inner.fold_reason,
                          delassus_products=self._counts()[0] - products,
                          ksp_iterations=ksp_its + self._counts()[1] - ksp_before,
                          ksp_type=ksp.getType(), pc_type=pc_name(ksp), ranks=self.comm.getSize(),
                          seconds=time.perf_counter() - start)
        return velocity, stress, strain, statistics

    def _no_stress(self):
        """λ = 0 at the points of this rank's discretisation."""
        return np.zeros(self.disc.n_points * self.disc.stress_size)

    def _interior_point(self, l, k):
        start = time.perf_counter()
        rheo = self.rheology
        u_order, s_order = self.order          # (one rank: the PETSc numbering's vectors in scikit-fem's order)
        stats, u, lam, gamma = solve_primal(self.A_whole, self.H_whole, l.array[u_order], k.array[s_order], self.law,
                                            rheo["mu"], rheo["bi"], self.test)
        statistics = self._statistics(stats, lam.ravel(), gamma)
        statistics.update(solver="interior_point", interior_point_iterations=stats.inner_iterations,
                          delassus_products=0, ranks=1, seconds=time.perf_counter() - start)
        return u, lam, gamma.reshape(lam.shape), statistics

    def _primal_dual(self, l, k):
        numbering, start = self.numbering, time.perf_counter()
        l_p, k_p = l.copy(), k.copy()
        try:
            stats, u, lam, gamma = self.primal_dual.solve(l_p, k_p)
        finally:
            l_p.destroy(), k_p.destroy()
        s = self.disc.stress_size
        statistics = self._statistics(stats, lam, gamma)
        velocity = numbering.local_values(u, "velocity")
        stress = numbering.local_values(lam, "stress").reshape(-1, s)
        strain = numbering.local_values(gamma, "stress").reshape(-1, s)
        system = self.primal_dual.system
        ksp = system.ksp
        statistics.update(solver="primal_dual", primal_dual_form=self.primal_dual.form, primal_dual_system=system.name,
                          primal_dual_iterations=stats.iterations,
                          factorisations=stats.inner_iterations, delassus_products=0,
                          pc_type=ksp.getPC().getType(), factor_package=ksp.getPC().getFactorSolverType(),
                          ranks=self.comm.getSize(), seconds=time.perf_counter() - start)
        for vec in (u, lam, gamma):
            vec.destroy()
        return velocity, stress, strain, statistics

    def _statistics(self, stats, lam, gamma):
        law = self.law
        return {
            "converged": stats.converged,
            "stopping_test": self.test.describe(),
            "fixed_point_iterations": stats.iterations,
            "inner_iterations": stats.inner_iterations,
            "stopping_residual": stats.residual,
            "stopping_residual_kind": stats.residual_kind,
            "alart_curnier_residual": law.alart_curnier(lam, gamma),
            "de_saxce_residual": law.de_saxce(lam, gamma),
            "fischer_burmeister_residual": law.fischer_burmeister(lam, gamma),
            "history": labelled(stats.history),
            "fold_history": labelled(stats.fold_history, FOLD_HISTORY_COLUMNS),
        }

    def destroy(self):
        """What the set-up made (A and H are the system's: its owner destroys them)."""
        if self.kind in ("primal_dual", "auto") and self.primal_dual:
            self.primal_dual.destroy()
        if self.kind in ("projected_gradient", "auto"):
            stiffened = (self.inner.V, self.inner.V_context.ksp) if self.inner.V else ()
            for obj in (self.tao, self.W, self.ksp, *stiffened):
                obj.destroy()


def dof_coordinates(disc, numbering):
    """The velocity Vec of each dof's node coordinate along the dof's
    component (the global numbering interleaves a node's d components:
    the rigid-body modes of :func:`..linalg.delassus.velocity_solver`)."""
    component = numbering.indices("velocity") % disc.dim
    return numbering.vector(disc.basis.doflocs[component, np.arange(disc.basis.N)], "velocity")


def _whole(mat, rows, columns):
    """A one-rank PETSc matrix as scipy, in the scikit-fem numbering of its
    discretisation (``rows``, ``columns``: the PETSc index of each; the
    Clarabel baseline's input)."""
    import scipy.sparse as sp
    return sp.csr_matrix(mat.getValuesCSR()[::-1], shape=mat.getSize())[rows][:, columns]


def solve_creeping(case, comm=None):
    """Discretise ``case``, set up its problem and solve it once; the
    statistics count the set-up's Delassus products and KSP iterations too."""
    kernels.compile_all()       # outside the timings (numba's cache)
    start = time.perf_counter()
    parts = {}
    disc, numbering, system = distribute_case(case, comm, parts)
    timings = {"assembly": time.perf_counter() - start, "assembly_parts": parts}
    try:
        problem = CreepingProblem(disc, system, case["rheology"], comm, numbering=numbering)
        try:
            velocity, stress, strain, statistics = problem.solve()
        finally:
            problem.destroy()
    finally:
        system.destroy()
    timings.update(setup=problem.setup_seconds, solve=statistics.pop("seconds"))
    statistics["delassus_products"] += problem.setup_products
    if "ksp_iterations" in statistics:
        statistics["ksp_iterations"] += problem.setup_ksp_iterations
    return CreepingSolution(disc=disc, velocity=velocity, stress=stress, strain=strain,
                            statistics=statistics, timings=timings, numbering=numbering)
