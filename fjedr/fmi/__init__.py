"""FMI 2.0 at run time: the fmpy master (:mod:`.cosim`), port maps, SSP files, FMU state, external masters."""
