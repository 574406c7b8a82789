"""gaitioc: inverse optimal control of human gait with musculoskeletal models."""
import os as _os

# One thread per process for BLAS/OpenMP inside IPOPT-MUMPS: IOC and batches parallelise across
# processes, and threaded MUMPS on these small KKT systems spends its time spinning (measured).
_os.environ.setdefault("OMP_NUM_THREADS", "1")
__version__ = "0.1.0"
