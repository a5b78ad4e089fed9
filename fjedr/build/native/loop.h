/* loop.h - the sampled closed loop of fjedr.sim.simulate in C: the FAT controller (fat.c) and the
 * plant (plant.c) in one call, no Python between samples.
 *
 * Timing (as fjedr.sim): for k = 0..steps, t_k = k ts: y_k = measure(x_k, k); u_k = fat_step(t_k, y_k);
 * the plant integrates [t_k, t_k+1] with sat(u_k) (delay 0) or sat(u_{k-1}) (delay 1, u_{-1} = 0) and
 * phi(t_k) held.  Row k of the outputs holds x_k, the measurement, u_k, the applied voltage, the
 * spring torque and energy of x_k, and the controller's diagnostics at t_k. */
#ifndef FJEDR_LOOP_H
#define FJEDR_LOOP_H

#include "fat.h"
#include "plant.h"

#ifdef __cplusplus
extern "C" {
#endif

enum {
    LOOP_OK = 0,
    LOOP_E_CONTROLLER = 1,   /* fat_step failed (*where = the row; *detail = its return code) */
    LOOP_E_PLANT = 2,        /* plant_step failed (*where = the row; *detail = its return code) */
    LOOP_E_RUNAWAY = 3,      /* x_k beyond the plausible bound (*where = k; *detail = the state index) */
    LOOP_E_SIZE = 4          /* the controller and the plant have different n */
};

/* Buffers (row-major, steps + 1 rows each): X 5n, MEAS 2n (theta, theta_m), U n, UA n, TAU n,
 * ENERGY 1, DIAG FAT_NDIAG(n).  Any buffer may be NULL (not written).  Returns LOOP_OK or an
 * error with the rows before *where written. */
int loop_run(plant_model *plant, fat_ctrl *ctrl, long long steps, double ts, const double *x0, int delay,
             int velocity_measured, double *X, double *MEAS, double *U, double *UA, double *TAU, double *ENERGY,
             double *DIAG, long long *where, int *detail);

#ifdef __cplusplus
}
#endif
#endif
