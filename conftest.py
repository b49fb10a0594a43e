"""Test-session setup shared by every test path (tests/ and the doctests of the packages).

One BLAS thread per pytest-xdist worker: the suite is thousands of small least-squares problems, and two
workers each running two OpenBLAS threads on two cores took 3-4 times longer (test_cascade.py: 195 s against
50 s). Set before numpy is imported (here, before any test module); an explicit setting in the environment
wins.
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
