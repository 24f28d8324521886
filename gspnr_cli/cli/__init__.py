"""The ``gspnr`` command line: one module per command group, the shared options and error
handling in :mod:`gspnr_cli.cli.common`, the application assembled in :mod:`gspnr_cli.cli.app`."""

import os

# One BLAS/OpenMP thread per process unless the user says otherwise: threaded BLAS inside scipy's
# sparse solvers spins when its threads cannot get a core (`gspnr evaluate` of the solar farm took
# 59.8 s beside busy processes with the default threads, 7.6 s with one; on a quiet machine one
# thread is as fast), and `simulate --jobs` runs several processes. Set before numpy loads BLAS.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from gspnr_cli.cli.app import app, main  # noqa: E402

__all__ = ["app", "main"]
