/* fat.h - the FAT robust adaptive voltage controller of fjedr as a C99 library.
 *
 * The same discrete-time controller as fjedr.controller.FatController (eqs. (7), (13),
 * (15), (19) and the corrected update laws (25) of the paper, see docs/derivation.md;
 * optionally the observer of eta - eta_hat and the motor lead of its section 9):
 * libm only, no allocation, no global state.  A controller is one fat_ctrl struct (put it
 * where you like: static, stack, heap); fat_init() sets it up from fat_params, fat_step()
 * runs one sample.  Units are SI; motor-side quantities are before the transmission r.
 *
 *     fat_params p;  fat_ctrl c;  char msg[256];
 *     fat_default_params(&p, 1, 5, 0.01);          // n = 1 joint, beta = 5, Ts = 10 ms
 *     p.r[0] = 1.0; p.u_max[0] = 10.0;              // ... set gains, reference ...
 *     if (fat_check(&p, msg, sizeof msg)) { puts(msg); return 1; }
 *     fat_init(&c, &p);
 *     for (k = 0; ; ++k) {                          // every Ts: measure, step, apply u
 *         fat_step(&c, k * p.ts, theta, theta_m, NULL, NULL, NULL, NULL, u);
 *     }
 *
 * FAT_NMAX and FAT_BETA_MAX bound n and beta at compile time (default 6 and 16); define
 * them smaller for a small target (the FMU build sets them to its n and beta).
 */
#ifndef FJEDR_FAT_H
#define FJEDR_FAT_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

#ifndef FAT_NMAX
#define FAT_NMAX 6
#endif
#ifndef FAT_BETA_MAX
#define FAT_BETA_MAX 16
#endif
#define FAT_NCOL (2 * FAT_NMAX + 2)

/* Version of the library and of the state layout of fat_get_state() (2: the eta observer). */
#define FAT_VERSION 2
/* The "version" of the state of a controller with parameters p, as FatController.get_state() writes it:
 * 1 = the paper's controller, 2 = with the eta observer (tau_eta > 0), whose memories the state then holds. */
#define FAT_STATE_VERSION(p) ((p)->tau_eta > 0.0 ? 2 : 1)

/* Codes of the text settings, 1-based as in the FMU (same order as fjedr's FatParams). */
enum { FAT_VELOCITY_MEASURED = 1, FAT_VELOCITY_ESTIMATED = 2 };
enum { FAT_REF_SINUSOID = 1, FAT_REF_QUINTIC = 2, FAT_REF_EXTERNAL = 3 };
enum { FAT_REGRESSOR_MEASURED = 1, FAT_REGRESSOR_DESIRED = 2 };

/* Return codes of fat_step() and fat_check(). */
enum {
    FAT_OK = 0,
    FAT_E_INPUT = 1,      /* an input is NaN/Inf or missing; state unchanged */
    FAT_E_OVERFLOW = 2,   /* the command is not finite although every input is; state unchanged */
    FAT_E_PARAM = 3,      /* a parameter violates its rule (fat_check) */
    FAT_E_STATE = 4       /* a state buffer is foreign or corrupt (fat_set_state) */
};

/* Parameters: the fields of fjedr.controller.FatParams.  Per-joint arrays hold n entries. */
typedef struct fat_params {
    int n;                       /* number of joints, 1..FAT_NMAX */
    int beta;                    /* number of Fourier basis terms, 1..FAT_BETA_MAX */
    double ts;                   /* sample time Ts, s */
    double r[FAT_NMAX];          /* transmission ratio */
    double u_max[FAT_NMAX];      /* voltage limit, V */
    double K_D[FAT_NMAX];        /* gain on S in theta_md, eq. (13), s */
    double Kb_hat[FAT_NMAX];     /* back-EMF estimate, eq. (15), V*s/rad */
    double alpha[FAT_NMAX];      /* motor-error gain, eq. (15), 1/s */
    double Lambda[FAT_NMAX];     /* filtered-error bandwidth, eq. (7), 1/s */
    double Q_D[FAT_NMAX], Q_C[FAT_NMAX], Q_g[FAT_NMAX], Q_eta[FAT_NMAX];             /* learning weights */
    double sigma_D[FAT_NMAX], sigma_C[FAT_NMAX], sigma_g[FAT_NMAX], sigma_eta[FAT_NMAX]; /* leakage */
    double omega;                /* fundamental of the Fourier basis, rad/s */
    int velocity;                /* FAT_VELOCITY_MEASURED or FAT_VELOCITY_ESTIMATED */
    double tau_v;                /* filter time constant on the estimated link velocity, s (0 = none) */
    double tau_md;               /* filter time constant on dtheta_md, s (0 = none) */
    double D_hat0[FAT_NMAX], C_hat0[FAT_NMAX], g_hat0[FAT_NMAX], eta_hat0[FAT_NMAX]; /* initial weights */
    int ref_kind;                /* FAT_REF_SINUSOID, FAT_REF_QUINTIC or FAT_REF_EXTERNAL */
    double ref_offset[FAT_NMAX], ref_amplitude[FAT_NMAX], ref_frequency[FAT_NMAX]; /* rad, rad, Hz */
    double ref_q0[FAT_NMAX], ref_q1[FAT_NMAX];   /* quintic end points, rad */
    double ref_t0, ref_t1;                       /* quintic start and end time, s */
    int regressor;               /* signals at D_hat, C_hat in eq. (13) and their laws: FAT_REGRESSOR_MEASURED
                                    (dv, v of eq. (7), the paper) or FAT_REGRESSOR_DESIRED (ddtheta_d, dtheta_d) */
    int hold_saturated;          /* 1: hold the weights of joint j while its command is clipped */
    double tau_eta;              /* time constant of the observer of eta - eta_hat, s (0 = no observer, the paper) */
    double tau_m;                /* filter time constant on the estimated motor velocity of the observer, s */
    double Tm_hat[FAT_NMAX];     /* nominal motor time constant of the observer and the lead, s (> 0 needs tau_eta > 0) */
    double tau_lead;             /* filter time constant on dv_m/dt in the lead Kb_hat Tm_hat dv_m/dt, s */
    double Q_g_order_power;      /* p: the W_g terms of harmonic order k >= 1 learn with Q_g / k^p (0 = Q_g, the paper) */
} fat_params;

/* Diagnostics written by fat_diagnostics(), in this order (the FMU's output order):
 * u, e, S, e_theta, theta_md, dtheta_md, theta_d, dtheta, u_unsat, eta_hat, eta_obs, g_hat (n each),
 * D_hat, C_hat (n*n each, row-major), norm_W_D, norm_W_C, norm_W_g, norm_W_eta.
 * eta_obs is the observer's part of the eta estimate (V), zeros without the observer. */
#define FAT_NDIAG(n) (12 * (n) + 2 * (n) * (n) + 4)
/* Memories of the eta observer, in the order of fjedr.controller.OBSERVER_KEYS (zero at reset). */
enum { FAT_O_THETA_M_PREV, FAT_O_DTHETA_M_EST, FAT_O_DDTHETA_M_F, FAT_O_LOWPASS, FAT_O_ETA_OBS, FAT_O_U_PREV,
       FAT_O_ETA_HAT_PREV, FAT_O_V_M_PREV, FAT_O_DV_M, FAT_O_COUNT };

/* The controller: parameters, precomputed gains and state.  Treat as opaque. */
typedef struct fat_ctrl {
    fat_params p;
    int has_sigma;
    double r_inv[FAT_NMAX];
    double inv_q[FAT_NMAX][FAT_NCOL], sigma[FAT_NMAX][FAT_NCOL];
    double inv_q_g[FAT_NMAX][FAT_BETA_MAX];        /* 1 / (Q_g / k^p) per term of the g column */
    double kw[FAT_BETA_MAX], phase[FAT_BETA_MAX];
    double ref_w[FAT_NMAX], ref_neg_a_w[FAT_NMAX], ref_a_w_w[FAT_NMAX];
    /* state */
    long long k;                                   /* samples taken */
    double W[FAT_NMAX][FAT_NCOL][FAT_BETA_MAX];    /* packed weights [W_D | W_C | W_g | W_eta] */
    double theta_prev[FAT_NMAX], dtheta_est[FAT_NMAX], theta_md_prev[FAT_NMAX], dtheta_md[FAT_NMAX];
    double last[11][FAT_NMAX];                     /* per-joint diagnostics of the last sample */
    double D_hat[FAT_NMAX][FAT_NMAX], C_hat[FAT_NMAX][FAT_NMAX];
    double obs[FAT_O_COUNT][FAT_NMAX];             /* eta observer memories (used only if tau_eta > 0) */
} fat_ctrl;

/* The paper's defaults (FatParams defaults) for n joints; r and u_max are set to 1 and 10 V. */
void fat_default_params(fat_params *p, int n, int beta, double ts);

/* FAT_OK, or FAT_E_PARAM with a one-line message "key = value: rule" in msg (may be NULL). */
int fat_check(const fat_params *p, char *msg, size_t len);

/* Set up c from p (checked with fat_check first) and reset it. */
void fat_init(fat_ctrl *c, const fat_params *p);

/* Back to the initial weights, empty differentiator memories, sample counter 0. */
void fat_reset(fat_ctrl *c);

/* One sample at time t (s): writes the clipped command u[n] (V), then updates the weights.
 * theta, theta_m: measured link and motor angles (rad).  dtheta: measured link velocity
 * (rad/s), needed with FAT_VELOCITY_MEASURED, else ignored (may be NULL).  theta_d,
 * dtheta_d, ddtheta_d: external reference (NULL: the built-in reference; with theta_d given,
 * a NULL derivative is 0).  Returns FAT_OK, FAT_E_INPUT (bad_input, if not NULL, gets the
 * index 0..6 of the offending argument t, theta, theta_m, dtheta, theta_d, dtheta_d,
 * ddtheta_d) or FAT_E_OVERFLOW; on error the state and u are unchanged. */
int fat_step(fat_ctrl *c, double t, const double *theta, const double *theta_m, const double *dtheta,
             const double *theta_d, const double *dtheta_d, const double *ddtheta_d, double *u,
             int *bad_input);

/* The FAT_NDIAG(n) diagnostics of the last sample (zeros before the first) into out. */
void fat_diagnostics(const fat_ctrl *c, double *out);

/* State as doubles: [version, n, beta, ts, k, W (n*(2n+2)*beta), theta_prev, dtheta_est,
 * theta_md_prev, dtheta_md (n each), last (11n), D_hat, C_hat (n*n each), observer (FAT_O_COUNT*n)];
 * version is FAT_STATE_VERSION(p); a version-1 state carries zeros as observer memories (not read back). */
size_t fat_state_size(int n, int beta);
void fat_get_state(const fat_ctrl *c, double *buf);
/* FAT_OK, or FAT_E_STATE (c unchanged) if buf is not a state of a controller with this n, beta, ts
 * and state version (1 without, 2 with the eta observer). */
int fat_set_state(fat_ctrl *c, const double *buf, size_t len);

/* One sample with the FMU's buffers: in = [theta, theta_m, dtheta, theta_d, dtheta_d, ddtheta_d]
 * (n each; dtheta used only with FAT_VELOCITY_MEASURED, the reference only with FAT_REF_EXTERNAL),
 * out = the FAT_NDIAG(n) diagnostics of fat_diagnostics() (u first).  Every entry of in, used or
 * not, must be finite (as the FMUs require): else FAT_E_INPUT with *bad_input = FAT_IO_BAD + its
 * index.  Otherwise returns as fat_step(); out is unchanged on error. */
#define FAT_IO_BAD 100
int fat_step_io(fat_ctrl *c, double t, const double *in, double *out, int *bad_input);

/* sizeof(fat_params) and sizeof(fat_ctrl) of this build (for bindings and allocation). */
size_t fat_params_size(void);
size_t fat_ctrl_size(void);

#ifdef __cplusplus
}
#endif
#endif
