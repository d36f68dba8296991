"""The co-simulation layer: master, scenarios, analyses, sweeps, the `spacerobot` command.

The numerical work here and in the FMUs it hosts is many small matrix products; OpenBLAS's
threads only make them slower (measured: the paper scenario's 20 s took 68 s instead of 21 s
with OpenBLAS's default thread count on this 2-core machine), so unless the user chose
otherwise, one thread. This takes effect when orchestrator is imported before numpy (the
`spacerobot` command, the sweep workers); tests/conftest.py and the benchmarks do the same.
"""
import os as _os

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_name, "1")
del _name
