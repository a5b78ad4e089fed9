/* fmi3_fat.c - FMI 3.0 co-simulation interface of the native FAT controller FMUs.
 *
 * The FMI 2.0 implementation (fmi2_fat.c) with its fmi2* functions renamed to names unique to
 * this FMU (fmi3_glue.h), then the FMI 3.0 functions on top of it (fmi3_adapter.c, fj3_vars.h:
 * the per-joint ports as arrays, D_hat and C_hat as n*n arrays) and the FMI 3.0 functions this
 * FMU does not provide (fmi3_stubs.h).  Compile this one file. */
#include "fmi3_glue.h"
#include "fmi2_fat.c"
#include "fmi3Functions.h"
#include "fj3_vars.h"
#include "fmi3_adapter.c"
#include "fmi3_stubs.h"
