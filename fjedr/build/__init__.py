"""Building the FMUs: specs, the pythonfmu build and modelDescription (:mod:`.fmu_build`), the native C FMU (:mod:`.native`)."""
