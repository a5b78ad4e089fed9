/* fmi_live.h - the table of live instances of an FMU binary (the native controller FMU, fmi2_fat.c, and the
 * pythonfmu FMUs' loader, fmu_src/fjedr_fmi_loader.c: one translation unit each, which includes this file).
 *
 * fmi2FreeInstance is null-safe and idempotent: an instance is freed only if it is
 * live (instantiated here and not yet freed); a second free, or a free of a pointer
 * this FMU never returned, does nothing.  A tiny lock guards the table: FMI lets a
 * host create and free instances from several threads. */
#ifndef FMI_LIVE_H
#define FMI_LIVE_H

#include <stdatomic.h>
#define LIVE_MAX 1024
static void *live[LIVE_MAX];
static atomic_flag live_lock = ATOMIC_FLAG_INIT;

static void live_acquire(void) { while (atomic_flag_test_and_set(&live_lock)) {} }
static void live_release(void) { atomic_flag_clear(&live_lock); }

/* 1 if p was recorded as live (a free slot was found), 0 if the table is full */
static int live_add(void *p)
{
    int k, ok = 0;
    live_acquire();
    for (k = 0; k < LIVE_MAX && !ok; ++k)
        if (!live[k]) {
            live[k] = p;
            ok = 1;
        }
    live_release();
    return ok;
}

/* 1 if p was live (and is no longer), 0 if it was not */
static int live_remove(void *p)
{
    int k, found = 0;
    if (!p) return 0;
    live_acquire();
    for (k = 0; k < LIVE_MAX && !found; ++k)
        if (live[k] == p) {
            live[k] = NULL;
            found = 1;
        }
    live_release();
    return found;
}

#endif
