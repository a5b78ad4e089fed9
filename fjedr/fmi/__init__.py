"""FMI 2.0 at run time: the fmpy master (:mod:`.cosim`, its FMU instances :mod:`.slave`, loop wiring :mod:`.wiring`,
results :mod:`.result`), the external masters (:mod:`.external`), port maps, SSP files, FMU state."""
