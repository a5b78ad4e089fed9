/* fat_loop.c - the FAT controller as a C library in a sampled loop (see docs/native.md).
 *
 * Build (no Python, no FMI):  cc -std=c99 -O2 -ffp-contract=off -I<fjedr>/native fat_loop.c \
 *                                 <fjedr>/native/fat.c -lm -o fat_loop
 * Run:                        fat_loop N R U_MAX < samples.txt > commands.txt
 *
 * Each input line holds one sample: theta[1..N] theta_m[1..N] (rad).  Each output line holds
 * the command u[1..N] (V) computed at t_k = k*Ts.  On a real rig the two I/O lines of the loop
 * become "read the encoders" and "write the amplifier", run every Ts by a timer interrupt.
 * Parameters: the paper's defaults (fat_default_params), transmission ratio R, limit U_MAX. */
#include <stdio.h>
#include <stdlib.h>

#include "fat.h"

int main(int argc, char **argv)
{
    static fat_ctrl ctrl; /* static: no allocation at all */
    fat_params p;
    double theta[FAT_NMAX], theta_m[FAT_NMAX], u[FAT_NMAX];
    char msg[256];
    int n, j, rc, bad;
    long k;

    if (argc != 4) {
        fprintf(stderr, "usage: %s N R U_MAX < samples.txt\n", argv[0]);
        return 2;
    }
    n = atoi(argv[1]);
    fat_default_params(&p, n, 5, 0.01); /* n joints, beta = 5, Ts = 10 ms */
    for (j = 0; j < n && j < FAT_NMAX; ++j) {
        p.r[j] = atof(argv[2]);
        p.u_max[j] = atof(argv[3]);
    }
    if (fat_check(&p, msg, sizeof msg) != FAT_OK) { /* the parameter rules of fjedr's FatParams */
        fprintf(stderr, "fat_loop: invalid parameter %s\n", msg);
        return 2;
    }
    fat_init(&ctrl, &p);

    for (k = 0;; ++k) {
        for (j = 0; j < n; ++j)                   /* read the sensors ... */
            if (scanf("%lf", &theta[j]) != 1)
                return 0;
        for (j = 0; j < n; ++j)
            if (scanf("%lf", &theta_m[j]) != 1)
                return 1;
        rc = fat_step(&ctrl, k * p.ts, theta, theta_m, NULL, NULL, NULL, NULL, u, &bad);
        if (rc != FAT_OK) {                       /* NaN/Inf input or overflow: state unchanged */
            fprintf(stderr, "fat_loop: sample %ld rejected (code %d, input %d)\n", k, rc, bad);
            return 1;
        }
        for (j = 0; j < n; ++j)                   /* ... write the amplifier */
            printf("%.17g%c", u[j], j + 1 < n ? ' ' : '\n');
    }
}
