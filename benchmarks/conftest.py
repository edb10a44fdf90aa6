"""Benchmarks run on one core: pin BLAS/OpenMP threads before numpy loads."""

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")
