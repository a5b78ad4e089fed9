"""fjedr: robust adaptive (FAT) control of voltage-saturated flexible-joint electrically driven robots."""
import os as _os

# One BLAS thread.  fjedr's matrices are a few entries wide (threads only cost), and with
# OpenBLAS worker threads alive a process that has loaded PythonFMU FMUs aborted at exit in
# about one run in ten ("corrupted double-linked list" in OpenBLAS's thread shutdown; 6 of 50
# runs of `fjedr reproduce`, 0 of 60 with one thread).  Must be set before numpy is imported;
# a value the user set is kept.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

__version__ = "0.1.0"
