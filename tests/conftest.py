"""Suite-wide set-up: one BLAS thread in the test process, as in every worker.

Several tests compare a sweep run in this process with the same sweep run by worker processes
(a process pool, a Dask cluster), byte for byte. Workers always run one BLAS thread
(uagrasp.experiments.runner.single_thread_env); a multi-threaded BLAS in this process would sum
large products in another order and differ in the last bits, which 20 grasps amplify. The
variables must be set before numpy loads, hence here, in the first module pytest imports.
"""

import os

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_name] = "1"
