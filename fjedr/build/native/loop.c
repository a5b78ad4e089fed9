/* loop.c - the closed loop of fjedr.sim.simulate in C (see loop.h). */
#include <math.h>
#include <string.h>

#include "loop.h"

#if !defined(__GNUC__) || defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif

int loop_run(plant_model *plant, fat_ctrl *ctrl, long long steps, double ts, const double *x0, int delay,
             int velocity_measured, double *X, double *MEAS, double *U, double *UA, double *TAU, double *ENERGY,
             double *DIAG, long long *where, int *detail)
{
    const int n = plant->n, nx = 5 * n, nd = FAT_NDIAG(n);
    double x[PLANT_NX], th[PLANT_NMAX], thm[PLANT_NMAX], dth[PLANT_NMAX], u[PLANT_NMAX], u_held[PLANT_NMAX],
        phi[PLANT_NMAX];
    long long k;
    int i, rc, bad;
    *where = 0;
    *detail = 0;
    if (ctrl->p.n != n)
        return LOOP_E_SIZE;
    memcpy(x, x0, sizeof(double) * nx);
    for (i = 0; i < n; ++i)
        u_held[i] = 0.0;
    if ((bad = plant_check_state(plant, x)) >= 0) {
        *detail = bad;
        return LOOP_E_RUNAWAY;
    }
    for (k = 0; k <= steps; ++k) {
        const double t = (double)k * ts;
        const double *u_now;
        plant_measure(plant, x, k, th, thm);
        for (i = 0; i < n; ++i)
            dth[i] = x[n + i];
        rc = fat_step(ctrl, t, th, thm, velocity_measured ? dth : NULL, NULL, NULL, NULL, u, &bad);
        if (rc != FAT_OK) {
            *where = k;
            *detail = rc;
            return LOOP_E_CONTROLLER;
        }
        u_now = delay ? u_held : u;
        if (X) memcpy(X + k * nx, x, sizeof(double) * nx);
        if (MEAS) {
            memcpy(MEAS + k * 2 * n, th, sizeof(double) * n);
            memcpy(MEAS + k * 2 * n + n, thm, sizeof(double) * n);
        }
        if (U) memcpy(U + k * n, u, sizeof(double) * n);
        if (UA)
            for (i = 0; i < n; ++i) {
                double um = plant->p.u_max[i], v = u_now[i] > -um ? u_now[i] : -um;
                UA[k * n + i] = v < um ? v : um;
            }
        if (TAU) plant_spring_torque(plant, x, TAU + k * n);
        if (ENERGY) ENERGY[k] = plant_energy(plant, x);
        if (DIAG) fat_diagnostics(ctrl, DIAG + k * nd);
        if (k < steps) {
            plant_disturbance(plant, t, phi);
            rc = plant_step(plant, x, ts, u_now, phi);
            if (rc != PLANT_OK) {
                *where = k + 1;
                *detail = rc;
                return LOOP_E_PLANT;
            }
            if ((bad = plant_check_state(plant, x)) >= 0) {
                *where = k + 1;
                *detail = bad;
                if (X)
                    memcpy(X + (k + 1) * nx, x, sizeof(double) * nx);
                return LOOP_E_RUNAWAY;
            }
        }
        memcpy(u_held, u, sizeof(double) * n);
    }
    *where = steps + 1;
    return LOOP_OK;
}
