/* plant.h - the FJEDR plant of fjedr (eqs. (1)-(4) of the paper) as a C99 library.
 *
 * The same model and integrator as fjedr.plant.Plant + fjedr.integrate.Integrator for the
 * closed-form rigid models (single_link, planar_2link) and for serial chains of revolute joints
 * from a URDF (kind urdf: D, C, g from per-joint tables that fjedr.build.native.urdf generates from
 * Pinocchio's model of the file): libm only, no allocation, no global state.  A plant is one
 * plant_model struct (static, stack or heap: it is large, about 520 kB with PLANT_NMAX 3 and 2 MB
 * with 6, because it holds the stage matrices and their workspace);
 * plant_init() sets it up from plant_params (linear part A, eigenvalues, substep, the
 * disturbance's random terms), plant_step() integrates one communication interval with
 * ETDRK4.  Units are SI; motor-side quantities are before the transmission r.
 *
 * State x (5n doubles): [theta (rad), dtheta (rad/s), theta_m (rad), dtheta_m (rad/s), i_a (A)].
 *
 * Random numbers (documented, seedable, and the same streams as numpy's):
 *   - the disturbance "noise" draws its 64 n frequencies and phases from
 *     numpy.random.default_rng(seed).uniform (SeedSequence -> PCG64 -> 53-bit doubles), as
 *     fjedr.plant.make_disturbance does;
 *   - the sensor noise of sample k is numpy.random.default_rng((seed, k)).standard_normal((2, n))
 *     (numpy's 256-layer ziggurat, tables computed by plant_init), as fjedr.plant.measure does.
 *
 *     plant_params p;  plant_model m;  char msg[256];
 *     plant_default_params(&p, PLANT_SINGLE_LINK);    // then set the values
 *     if (plant_init(&m, &p, msg, sizeof msg)) { puts(msg); return 1; }
 *     plant_step(&m, x, 0.01, u, phi);                // x <- x(t + 0.01 s)
 */
#ifndef FJEDR_PLANT_H
#define FJEDR_PLANT_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

#ifndef PLANT_NMAX
#define PLANT_NMAX 6
#endif
#define PLANT_NX (5 * PLANT_NMAX)
#define PLANT_NAUG (4 * PLANT_NX)        /* the augmented matrix of the phi-functions */
#define PLANT_PAD4(k) (((k) + 3) / 4 * 4)   /* k rounded up to a multiple of 4 */
#define PLANT_NOISE_TERMS 64             /* sinusoids of the band-limited disturbance noise */
#define PLANT_MAX_SUBSTEPS 10000         /* fjedr.limits.MAX_SUBSTEPS */
#define PLANT_ERROR_TOLERANCE 1e-5       /* fjedr.integrate.ERROR_TOLERANCE, rad */
#define PLANT_VERSION 1

/* Precision of the matrix exponential at initialisation: long double (80-bit extended on x86-64,
 * the same as double on arm64 macOS), so that its rounding is far below that of the reference. */
typedef long double plant_xreal;

enum { PLANT_SINGLE_LINK = 1, PLANT_PLANAR_2LINK = 2, PLANT_URDF = 3 };
/* disturbance kinds, 1-based as the FMU's disturbance.kind codes */
enum { PLANT_DIST_NONE = 1, PLANT_DIST_CONSTANT = 2, PLANT_DIST_SINUSOID = 3, PLANT_DIST_STEP = 4,
       PLANT_DIST_NOISE = 5 };
enum {
    PLANT_OK = 0,
    PLANT_E_INPUT = 1,    /* an input (u, phi, dt) is not finite; state unchanged */
    PLANT_E_STATE = 2,    /* the state after the step is not finite; state unchanged */
    PLANT_E_PARAM = 3,    /* a parameter violates its rule */
    PLANT_E_LIMIT = 4     /* an interval would need more than PLANT_MAX_SUBSTEPS substeps */
};

/* Parameters: the fields of fjedr.params.PlantParams (rigid, joint, measurement, disturbance). */
typedef struct plant_params {
    int kind;                        /* PLANT_SINGLE_LINK, PLANT_PLANAR_2LINK or PLANT_URDF */
    int n;                           /* joints: 1 or 2 (fixed by kind), 1..PLANT_NMAX for a URDF chain */
    double m, lc, I;                 /* single link: kg, m, kg*m^2 about the centre of mass */
    double m1, m2, l1, lc1, lc2, I1, I2;   /* planar 2-link: kg, kg, m, m, m, kg*m^2, kg*m^2 */
    double g0;                       /* gravitational acceleration, m/s^2 (along -z for a URDF chain) */
    /* URDF chain: joint i (0-based) is revolute about the unit axis urdf_axis[i] of its own frame, whose
     * placement in the frame of joint i - 1 (the world for i = 0) at zero angle is the rotation urdf_R[i]
     * (row-major) and the translation urdf_p[i] (m); the link it moves has the mass urdf_mass[i] (kg),
     * its centre of mass at urdf_com[i] (m) and the inertia urdf_I[i] (kg*m^2, row-major) about it, both
     * in the joint's frame.  These are Pinocchio's jointPlacements, axes and inertias of the file. */
    double urdf_R[PLANT_NMAX][9], urdf_p[PLANT_NMAX][3], urdf_axis[PLANT_NMAX][3];
    double urdf_mass[PLANT_NMAX], urdf_com[PLANT_NMAX][3], urdf_I[PLANT_NMAX][9];
    double K[PLANT_NMAX], J[PLANT_NMAX], B[PLANT_NMAX], r[PLANT_NMAX], Km[PLANT_NMAX], Kb[PLANT_NMAX],
        La[PLANT_NMAX], Ra[PLANT_NMAX], u_max[PLANT_NMAX];   /* joint table, SI (see fjedr.params) */
    double noise_std, quantum, quantum_m;   /* sensors: rad, rad (link side), rad (motor side) */
    long long meas_seed;             /* sensor noise seed, >= 1 */
    int dist_kind;                   /* PLANT_DIST_* */
    double dist_amplitude, dist_frequency, dist_t0;   /* V, Hz, s */
    long long dist_seed;             /* disturbance noise seed, >= 1 */
    double substep_per_period;       /* substep / shortest flexible period (fjedr: 1/40) */
} plant_params;

/* The plant: parameters, linear part, plan of the last interval length, workspace.  Opaque. */
typedef struct plant_model {
    plant_params p;
    int n, nx, ns;                   /* joints, 5n, rows of the stage selector S */
    double A[PLANT_NX][PLANT_NX];    /* linear part (fjedr.integrate.linear_part) */
    double S[4 * PLANT_NMAX][PLANT_NX];
    double omega_max, h_max;         /* rad/s, s */
    double mgl_D;                    /* single link: m g0 lc / (I + m lc^2) */
    double D0, mgl;                  /* single link: I + m lc^2, m g0 lc */
    double a2, b2, d2, g1, g2;       /* planar 2-link: the constants of fjedr.rigid.Planar2Link */
    double U0;                       /* URDF chain: gravity potential at theta = 0 (J) */
    /* URDF chain, read from the tables by plant_init: joint i turns about axis_sign[i] e_k with k = axis_k[i]
     * (-1: another axis), its placement rotation is the identity (R0_identity[i]), its link's inertia is
     * diagonal (I_diagonal[i]); the kinematics then leave out the products with 0 and 1 (same numbers). */
    int axis_k[PLANT_NMAX], R0_identity[PLANT_NMAX], I_diagonal[PLANT_NMAX];
    double axis_sign[PLANT_NMAX];
    double state_bound[PLANT_NX];
    double dist_w[PLANT_NMAX][PLANT_NOISE_TERMS], dist_phase[PLANT_NMAX][PLANT_NOISE_TERMS], dist_amp;
    double zig_w[256], zig_f[256];   /* ziggurat tables of the sensor noise */
    unsigned long long zig_k[256];
    /* plan for the interval length plan_dt */
    double plan_dt;
    int plan_m;
    /* stored column by column (G[s][j][i] is row i, column j; columns padded with zeros to a multiple of 4
     * rows), so that a product runs over four rows at once */
    double G[4][9 * PLANT_NMAX][PLANT_PAD4(4 * PLANT_NMAX)];   /* stage matrices on the leading part of z */
    double Y_new[10 * PLANT_NMAX][PLANT_PAD4(PLANT_NX)];
    double Y_err[10 * PLANT_NMAX][PLANT_PAD4(PLANT_NMAX)];
    /* integrator diagnostics */
    double last_error, error_estimate_max;   /* rad in theta */
    long long intervals_over_tolerance;
    /* workspace of the matrix exponential */
    plant_xreal aug[PLANT_NAUG * PLANT_NAUG];
    plant_xreal work[8][PLANT_NAUG * PLANT_NAUG];
    int piv[PLANT_NAUG];
} plant_model;

/* Defaults of fjedr.params for kind (every joint value 1, u_max 10 V, g0 9.81, no sensor model,
 * no disturbance, substep 1/40 of the period). */
void plant_default_params(plant_params *p, int kind);

/* PLANT_OK, or PLANT_E_PARAM with "key = value: rule" in msg (may be NULL). */
int plant_check(const plant_params *p, char *msg, size_t len);

/* Check p, then set m up: PLANT_OK or PLANT_E_PARAM with the message in msg. */
int plant_init(plant_model *m, const plant_params *p, char *msg, size_t len);

/* Substeps of an interval of dt seconds (0 if dt is not finite or needs more than PLANT_MAX_SUBSTEPS). */
int plant_substeps(const plant_model *m, double dt);

/* x (5n) <- the state dt seconds later with u (n, V) saturated to +-u_max (eq. 4) and the
 * disturbance phi (n, V; NULL = 0) held.  PLANT_OK, PLANT_E_INPUT, PLANT_E_LIMIT or
 * PLANT_E_STATE (x unchanged on error).  dt <= 0 leaves x as it is. */
int plant_step(plant_model *m, double *x, double dt, const double *u, const double *phi);

/* Use the given plan for intervals of dt seconds (until another dt is stepped): the stage matrices
 * G_0..G_3 (ns x 5n, 7n, 8n, 9n, row-major, one after the other; ns = n for the single link, 4n for
 * the planar arm), the update Y_new (5n x 10n) and the error rows Y_err (n x 10n) of
 * fjedr.integrate.Integrator._plan, for `substeps` substeps.  A host that computes the plan with
 * the same library as the Python plant (scipy.linalg.expm) gets its numbers bit for bit; without
 * it plant_step computes its own (in extended precision where the platform has it).
 * PLANT_OK or PLANT_E_INPUT. */
int plant_set_plan(plant_model *m, double dt, int substeps, const double *G, const double *Y_new,
                   const double *Y_err);

/* The built-in disturbance phi(t) (n, V) at time t (s). */
void plant_disturbance(const plant_model *m, double t, double *phi);

/* Measured angles of sample k: noise, then quantisation (fjedr.plant.measure). */
void plant_measure(const plant_model *m, const double *x, long long k, double *theta, double *theta_m);

/* Spring torque K (r theta_m - theta) (n, N*m) and stored energy (J) of the state x. */
void plant_spring_torque(const plant_model *m, const double *x, double *tau_s);
double plant_energy(const plant_model *m, const double *x);

/* The rigid-body terms of eq. (1) at (theta, dtheta) (n each): D (n x n, row-major), the Coriolis
 * matrix C (n x n, row-major; for a URDF chain the one of Pinocchio's computeCoriolisMatrix) and g (n).
 * Any output may be NULL. */
void plant_rigid_terms(const plant_model *m, const double *theta, const double *dtheta, double *D, double *C,
                       double *g);

/* D(theta) (n x n, row-major) of each of `rows` states X (rows x 5n) into D (rows x n x n). */
void plant_inertia_rows(const plant_model *m, const double *X, long long rows, double *D);

/* -1 if every |x_i| <= state_bound_i (fjedr.plant.plausible_state_bound), else the first bad index. */
int plant_check_state(const plant_model *m, const double *x);

/* The linear part A (5n x 5n, row-major), omega_max (rad/s), the substep bound h_max (s), and the
 * integrator's largest error estimate so far (rad) with the count of intervals over the tolerance. */
void plant_info(const plant_model *m, double *A, double *omega_max, double *h_max, double *error_estimate_max,
                long long *intervals_over_tolerance);

/* sizeof of the two structs of this build (for bindings). */
size_t plant_params_size(void);
size_t plant_model_size(void);

/* Raw generator (documented for tests): the first `count` 64-bit outputs of
 * numpy.random.default_rng(entropy) with entropy = the `nent` integers given. */
void plant_rng_raw(const long long *entropy, int nent, unsigned long long *out, int count);
/* count standard normal variates of numpy.random.default_rng(entropy).standard_normal. */
void plant_rng_normal(const plant_model *m, const long long *entropy, int nent, double *out, int count);

#ifdef __cplusplus
}
#endif
#endif
