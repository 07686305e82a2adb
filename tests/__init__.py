"""The test suite (run it with pytest; see README.md)."""

import os

# One BLAS thread per test process, set before anything imports numpy (this package is imported
# before conftest.py): xdist already runs a worker per core, and OpenBLAS's own threads then spin
# against each other (a small SVD took 20-30 ms instead of under 1 ms on a loaded 2-core
# machine). A value the caller set is kept.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
