# dd_sph: `make demo` runs the main job, `make test` runs the tests; both set up first.
PY      := .venv/bin/python
MPIEXEC ?= $(shell command -v mpiexec.openmpi || command -v mpiexec.mpich || echo .venv/bin/mpiexec)
export OMPI_ALLOW_RUN_AS_ROOT := 1
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM := 1
export OMPI_MCA_rmaps_base_oversubscribe := 1

.PHONY: setup demo test readme bench bench-setup bench-setup-pysph
setup:
	bash scripts/setup.sh

# the main job: the SPH dam break on 2 ranks, then its pictures (all in output/dam_break)
demo: setup
	bash jobs/dam_break.sh
	$(PY) -m dd_sph plot output/dam_break --movie

# serial tests (they also start mpiexec themselves for 1/2/3-rank comparisons),
# then the MPI-marked tests on 2 and on 3 ranks
test: setup
	$(PY) -m pytest -q --durations=25
	$(MPIEXEC) -n 2 $(PY) -m pytest -q --with-mpi -m mpi -p no:cacheprovider -o timeout=120
	$(MPIEXEC) -n 3 $(PY) -m pytest -q --with-mpi -m mpi -p no:cacheprovider -o timeout=120

readme:
	$(PY) scripts/update_readme.py

# benchmark table (and bench.json); LAMMPS and PySPH alongside when .venv-bench and
# .venv-pysph have them (python -m dd_sph.bench --help: --repeats, --only, --save)
bench: setup
	$(PY) -m dd_sph.bench --json bench.json

# LAMMPS from PyPI (with its own MPICH) in a venv of its own, away from dd_sph's Open MPI
bench-setup:
	test -x .venv-bench/bin/lmp || (python3 -m venv .venv-bench && .venv-bench/bin/pip install "lammps[mpi]")

# PySPH 1.0b2 for the harness's PySPH rows, in a venv of its own: pip builds it from the
# sdist (Cython, numpy, mako, compyle, cyarray; a C compiler with OpenMP), about 3.5 min
bench-setup-pysph:
	test -x .venv-pysph/bin/pysph || (python3 -m venv .venv-pysph && echo '*' > .venv-pysph/.gitignore && .venv-pysph/bin/pip install pysph==1.0b2)
