/* fmi3_plant.c - FMI 3.0 co-simulation interface of the native FJEDR plant FMUs.
 *
 * The FMI 2.0 implementation (fmi2_plant.c) with its fmi2* functions renamed and static
 * (fmi3_glue.h), then the FMI 3.0 functions on top of it (fmi3_adapter.c, fj3_vars.h: the
 * per-joint ports as arrays) and the FMI 3.0 functions this FMU does not provide (fmi3_stubs.h:
 * each logs why and returns fmi3Error).  Compile this one file. */
#include "fmi3_glue.h"
#include "fmi2_plant.c"
#include "fmi3Functions.h"
#include "fj3_vars.h"
#include "fmi3_adapter.c"
#include "fmi3_stubs.h"
