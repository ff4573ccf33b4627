"""quadsitl: ground-side tools and the quadsitl command line."""

import os as _os

# Plant and autopilot share two cores: one BLAS thread per process (multi-threaded
# BLAS calls were seen stalling for 8-24 ms).  Must run before numpy is imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")
