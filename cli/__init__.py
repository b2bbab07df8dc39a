"""The ``soclab`` command line, the top layer (docs/design.md §8): :mod:`.main` is the
script; every other module adds one group of subcommands through ``add_parser``.
Nothing outside this package imports it.
"""

import os

# One BLAS thread per process, set before numpy loads (worker processes inherit it):
# soclab parallelises over processes, and on a shared machine OpenBLAS's own threads
# turn each tiny linear-algebra call (the L-BFGS-B steps of the ratings fit) from
# microseconds into milliseconds. A value the caller set is kept.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
