# petgran — make setup, then make test.  See README.md.
SHELL := /bin/bash
VENV  := .venv
PY    := $(VENV)/bin/python
MPIEXEC := OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1 mpiexec
# libglu1-mesa ... libxft2: what gmsh's PyPI wheel loads, even headless (graded silo meshes)
DEBIAN_PACKAGES := python3-petsc4py python3-mpi4py python3-h5py python3-h5py-mpi python3-venv python3-matplotlib petsc-dev \
                   libglu1-mesa libgl1 libxcursor1 libxinerama1 libxft2
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
OUT ?= out

.PHONY: setup test test-serial test-mpi case-poiseuille case-silo case-silo-contrast case-silo-fields case-bagnold case-cylinder bench-inertial convergence bench-table2 bench-fig15 bench-tight bench-tight-mu01 bench-robustness bench-linear bench-primal-dual bench-parallel clean

setup: $(VENV)/.installed

# Debian packages (PETSc 3.18 with hypre, MUMPS, CHOLMOD; petsc4py, mpi4py, h5py and its MPI build for
# /usr/bin/python3: under mpiexec the ranks write fields.h5 together).
$(VENV)/.debian:
	@missing=$$(for p in $(DEBIAN_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  $(SUDO) apt-get update -qq && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq $$missing; \
	fi
	/usr/bin/python3 -m venv --system-site-packages $(VENV)
	touch $@

$(VENV)/.installed: $(VENV)/.debian pyproject.toml constraints.txt
	$(PY) -m pip install -q -c constraints.txt -e '.[test,bench,mesh]'
	$(PY) -c "import petgran, skfem, meshio, h5py, gmsh; from petsc4py import PETSc; print('petgran set up with PETSc', '.'.join(map(str, PETSc.Sys.getVersion())))"
	touch $@

test: test-serial test-mpi

test-serial: setup
	$(PY) -m pytest -q -m "not mpi"

test-mpi: setup
	$(MPIEXEC) -n 2 $(PY) -m pytest -q -m mpi -p no:cacheprovider

case-poiseuille: setup
	$(VENV)/bin/petgran run cases/poiseuille.toml --out $(OUT)/poiseuille

# The silo discharge batch (Table 1, Fig. 9): one run per outlet, two at a time, resumable; then the
# Beverloo fits, the table and the plot in $(OUT)/silo.  SILO="--mu 0.4", "--mu-i", "--outlets 0.5 1 2", "--quick"
case-silo: setup
	$(PY) scripts/silo_sweep.py --out $(OUT)/silo $(SILO)

# Fig. 9's remark: the default batch beside a Newtonian (mu 0) and a Bingham (mu 0, Bi 0.1) one, on
# log-log axes with free-exponent fits, in $(OUT)/silo_contrast (reuses finished runs of $(OUT)/silo)
case-silo-contrast: setup
	$(PY) scripts/silo_sweep.py --out $(OUT)/silo
	$(PY) scripts/silo_sweep.py --out $(OUT)/silo_newtonian --mu 0
	$(PY) scripts/silo_sweep.py --out $(OUT)/silo_bingham --mu 0 --bi 0.1
	$(PY) scripts/silo_contrast.py --out $(OUT)/silo_contrast $(OUT)/silo $(OUT)/silo_newtonian $(OUT)/silo_bingham

# The Bagnold layer on an incline (§6.1.3, Fig. 7): profiles against the closed forms, in $(OUT)/bagnold_sweep (about 1 min)
case-bagnold: setup
	$(PY) scripts/bagnold.py --out $(OUT)/bagnold_sweep

# Flow past a cylinder (§6.3, Fig. 13-14): drag against Froude number for three diameters, and the fields,
# in $(OUT)/cylinder_sweep (about 4 min; out/cylinder is the case's own run)
case-cylinder: setup
	$(PY) scripts/cylinder.py --out $(OUT)/cylinder_sweep

# App. B (Fig. 16-18): creeping against inertial fields, mu 0.3, Re 100, in $(OUT)/silo_fields
case-silo-fields: setup
	$(PY) scripts/silo_fields.py --out $(OUT)/silo_fields

# The primal-dual interior point against the default and Clarabel, its hard cases and its reach in mu by mesh
# (QUICK=1: Meshes 1-2; Mesh 4 and the mu limit by mesh: scripts/primal_dual.py --part mesh4, --part limits)
bench-primal-dual: setup
	$(PY) scripts/primal_dual.py --out bench/primal_dual $(if $(QUICK),--quick)

# Serial against two ranks, silo Meshes 3-4 and the 3D silo: wall time split, memory and MPI traffic per rank
# (about 35 min; QUICK=1: Mesh 3 alone)
bench-parallel: setup
	$(PY) scripts/parallel.py --out bench/parallel $(if $(QUICK),--quick)

# The inner path and the per-step tolerance of an inertial step, D = 0.5 to steady discharge (about 45 min)
bench-inertial: setup
	$(PY) scripts/inertial_step.py --out bench

convergence: setup
	$(PY) scripts/convergence.py --out bench

# Table 2 / Fig. 15 of the paper on the creeping silo: the committed bench/ files (QUICK=1: Meshes 1-2).
# Meshes 3-4 run the default and the Cadoux loops (Meshes 1-2 run every solver of the script).
VARIANTS := "default (folded admm)" "apgd, Cadoux loop (previous default)" "apgd, Cadoux loop, inner factor 0.5" \
            "admm, Cadoux loop"
# Mesh 2's reference is the default solver at FB < 1e-3 (the interior point needs minutes there);
# Mesh 3's is the interior point at FB < 2e-3 (it stalls near 1.1e-3), computed once (25 min) and kept in $(OUT)/references;
# Mesh 4 has no reference run (it would outlast the table): no velocity-error column there.
bench-table2 bench-fig15: setup
	$(PY) scripts/table2.py --out bench --meshes 1
	$(PY) scripts/table2.py --out bench --meshes 2 --ref-solver projected_gradient --ref-tol 1e-3 --sweep 0.1 --append
	$(if $(QUICK),,$(PY) scripts/table2.py --out bench --meshes 4 --solvers $(VARIANTS) --ref-solver none --sweep --append)
	$(if $(QUICK),,$(PY) scripts/table2.py --out bench --meshes 3 --solvers $(VARIANTS) "interior point (Clarabel)" \
	  --ref-solver interior_point --ref-tol 2e-3 --ref-cache $(OUT)/references --sweep --default-tols 5e-3 --append)

# Table 2's work-precision to FB 1e-8 (issue 17): every method on Meshes 1-2 at FB 1e-2 ... 1e-8 (about
# 30 minutes); references: the Coulomb form at FB 5e-7 (Mesh 1) and at 1.5e-4 (Mesh 2, where it stalls
# near 1.4e-4 and nothing here gets lower at mu = 0.5); Clarabel on Mesh 1 only (minutes per run on Mesh 2)
TIGHT := "default (folded admm)" "primal-dual, Coulomb form" "primal-dual, Cadoux form (30 iterations at most)"
bench-tight: setup
	$(PY) scripts/table2.py --out bench/tight --meshes 1 --solvers $(TIGHT) "interior point (Clarabel)" \
	  --tol 1e-8 --sweep 1e-2 1e-3 1e-4 1e-6 --sweep-solvers $(TIGHT) "interior point (Clarabel)" \
	  --ref-solver primal_dual --ref-tol 5e-7 --ranks 0
	$(PY) scripts/table2.py --out bench/tight --meshes 2 --solvers $(TIGHT) --tol 1e-8 --sweep 1e-2 1e-3 1e-4 1e-6 \
	  --sweep-solvers $(TIGHT) --ref-solver primal_dual --ref-tol 1.5e-4 --ranks 0 --append

# Table 2's work-precision where the Coulomb form converges on every mesh (issue 17): mu = 0.1, below
# Mesh 4's limit 0.225 (bench/primal_dual/limits.md), FB 1e-2 to 1e-6 on Meshes 1-4 (about 30 minutes);
# the velocity reference the Coulomb form at FB 2e-7; the Cadoux form on Meshes 1-3 only, the first-order
# path to FB 1e-4 (1e-3 on Mesh 4, where each decade below costs minutes)
TIGHT_MU := --set rheology.mu=0.1 --tol 1e-2 --ref-solver primal_dual --ref-tol 2e-7 --ranks 0 --sweep 1e-3 1e-4 1e-6
bench-tight-mu01: setup
	$(PY) scripts/table2.py --out bench/tight_mu01 $(TIGHT_MU) --meshes 1 2 3 --solvers $(TIGHT) \
	  --sweep-solvers "primal-dual, Coulomb form" "primal-dual, Cadoux form (30 iterations at most)" \
	  --default-tols 1e-3 1e-4
	$(PY) scripts/table2.py --out bench/tight_mu01 $(TIGHT_MU) --meshes 4 \
	  --solvers "default (folded admm)" "primal-dual, Coulomb form" --sweep-solvers "primal-dual, Coulomb form" \
	  --default-tols 1e-3 --append

# Delassus products over families of nearby silo meshes, tolerances and inner factors: the default
# (about 10 min), and the Cadoux loop alone (the previous default, about 30 min)
bench-robustness: setup
	$(PY) scripts/robustness.py --out bench --factors 0.1 0.2 0.3
	$(PY) scripts/robustness.py --out bench/cadoux --options="-petgran_inner_fold 0"

# The velocity solvers (CHOLMOD, MUMPS, CG + BoomerAMG, CG + GAMG) under the default nonsmooth solve, every
# Table 2 mesh and the 3D silo (h 0.5, 0.25), serial and mpiexec -n 2 (about 60 min: the AMGs in 3D)
bench-linear: setup
	$(PY) scripts/linear_solvers.py --out bench

clean:
	rm -rf $(OUT) .pytest_cache
