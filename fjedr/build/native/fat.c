/* fat.c - the FAT controller step in C99 (see fat.h).  Every expression follows the order of
 * operations of fjedr.controller so that the two agree to rounding (no fused multiply-add:
 * compile with -ffp-contract=off; the pragma below says so to compilers that honour it). */
#include "fat.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#if !defined(__GNUC__) || defined(__clang__) /* gcc ignores the standard pragma: use -ffp-contract=off */
#pragma STDC FP_CONTRACT OFF
#endif

#define PI 3.14159265358979323846

/* indices of fat_ctrl.last, in the order of fat_diagnostics() */
enum { L_U, L_E, L_S, L_ETH, L_THMD, L_DTHMD, L_THD, L_DTH, L_UUNSAT, L_ETA, L_G, L_COUNT };

void fat_default_params(fat_params *p, int n, int beta, double ts)
{
    int j;
    memset(p, 0, sizeof *p);
    p->n = n;
    p->beta = beta;
    p->ts = ts;
    p->omega = 0.4 * PI;
    p->velocity = FAT_VELOCITY_ESTIMATED;
    p->ref_kind = FAT_REF_SINUSOID;
    p->regressor = FAT_REGRESSOR_MEASURED;
    p->hold_saturated = 0;
    p->ref_t0 = 0.0;
    p->ref_t1 = 2.0;
    for (j = 0; j < FAT_NMAX; ++j) {
        p->r[j] = 1.0;
        p->u_max[j] = 10.0;
        p->K_D[j] = 200.0;
        p->Kb_hat[j] = 0.26;
        p->alpha[j] = 10.0;
        p->Lambda[j] = 10.0;
        p->Q_D[j] = 10.0;
        p->Q_C[j] = 10.0;
        p->Q_g[j] = 1.0;
        p->Q_eta[j] = 10.0;
        p->ref_offset[j] = 1.0;
        p->ref_amplitude[j] = 0.5;
        p->ref_frequency[j] = 0.2;
        p->ref_q0[j] = 0.0;
        p->ref_q1[j] = 1.0;
    }
}

/* ------------------------------------------------------------------ parameter rules */
enum { R_FINITE, R_POSITIVE, R_NONNEGATIVE };

static int bad(char *msg, size_t len, const char *key, int i, double x, const char *rule)
{
    if (msg && len) {
        if (i >= 0)
            snprintf(msg, len, "%s[%d] = %.17g: %s", key, i + 1, x, rule);
        else
            snprintf(msg, len, "%s = %.17g: %s", key, x, rule);
    }
    return FAT_E_PARAM;
}

/* fjedr.core.limits.MAX_MAGNITUDE and MIN_POSITIVE: the products and quotients of the laws stay finite */
#define FAT_MAX_MAGNITUDE 1e12
#define FAT_MIN_POSITIVE 1e-12

static int rule_ok(double x, int rule)
{
    if (!isfinite(x) || fabs(x) > FAT_MAX_MAGNITUDE)
        return 0;
    return rule == R_FINITE || (rule == R_POSITIVE && x >= FAT_MIN_POSITIVE) || (rule == R_NONNEGATIVE && x >= 0);
}

static const char *rule_text(double x, int rule)
{
    if (!isfinite(x))
        return "must be a finite number (NaN and inf are not allowed)";
    if (fabs(x) > FAT_MAX_MAGNITUDE)
        return "must be at most 1e+12 in magnitude (larger values overflow the products of the control law in "
               "double precision; fjedr.core.limits.MAX_MAGNITUDE)";
    if (rule == R_POSITIVE && x > 0)
        return "must be >= 1e-12 (its reciprocal enters the control law and must stay finite; "
               "fjedr.core.limits.MIN_POSITIVE)";
    return rule == R_POSITIVE ? "must be > 0" : rule == R_NONNEGATIVE ? "must be >= 0" : "must be a finite number";
}

#define CHECK_VEC(field, key, rule)                                                  \
    for (j = 0; j < p->n; ++j)                                                       \
        if (!rule_ok(p->field[j], rule))                                             \
            return bad(msg, len, key, j, p->field[j], rule_text(p->field[j], rule));
#define CHECK_SCALAR(field, key, rule)                                               \
    if (!rule_ok(p->field, rule))                                                    \
        return bad(msg, len, key, -1, p->field, rule_text(p->field, rule));

int fat_check(const fat_params *p, char *msg, size_t len)
{
    int j;
    if (p->n < 1 || p->n > FAT_NMAX)
        return bad(msg, len, "n", -1, p->n, "must be an integer in 1..FAT_NMAX of this build");
    if (p->beta < 1 || p->beta > FAT_BETA_MAX)
        return bad(msg, len, "beta", -1, p->beta, "must be an integer in 1..FAT_BETA_MAX of this build");
    if (!(isfinite(p->ts) && p->ts > 0))
        return bad(msg, len, "Ts", -1, p->ts, "must be > 0 (controller sample time, s)");
    CHECK_VEC(r, "r", R_POSITIVE)
    CHECK_VEC(u_max, "u_max", R_POSITIVE)
    CHECK_VEC(K_D, "K_D", R_POSITIVE)
    CHECK_VEC(Kb_hat, "Kb_hat", R_POSITIVE)
    CHECK_VEC(alpha, "alpha", R_POSITIVE)
    CHECK_VEC(Lambda, "Lambda", R_POSITIVE)
    CHECK_VEC(Q_D, "Q_D", R_POSITIVE)
    CHECK_VEC(Q_C, "Q_C", R_POSITIVE)
    CHECK_VEC(Q_g, "Q_g", R_POSITIVE)
    CHECK_VEC(Q_eta, "Q_eta", R_POSITIVE)
    CHECK_VEC(sigma_D, "sigma_D", R_NONNEGATIVE)
    CHECK_VEC(sigma_C, "sigma_C", R_NONNEGATIVE)
    CHECK_VEC(sigma_g, "sigma_g", R_NONNEGATIVE)
    CHECK_VEC(sigma_eta, "sigma_eta", R_NONNEGATIVE)
    CHECK_SCALAR(omega, "omega", R_POSITIVE)
    if (p->velocity != FAT_VELOCITY_MEASURED && p->velocity != FAT_VELOCITY_ESTIMATED)
        return bad(msg, len, "velocity", -1, p->velocity, "must be one of the codes 1 (measured), 2 (estimated)");
    CHECK_SCALAR(tau_v, "tau_v", R_NONNEGATIVE)
    if (p->regressor != FAT_REGRESSOR_MEASURED && p->regressor != FAT_REGRESSOR_DESIRED)
        return bad(msg, len, "regressor", -1, p->regressor, "must be one of the codes 1 (measured), 2 (desired)");
    if (p->hold_saturated != 0 && p->hold_saturated != 1)
        return bad(msg, len, "hold_saturated", -1, p->hold_saturated, "must be true or false");
    CHECK_SCALAR(tau_md, "tau_md", R_NONNEGATIVE)
    CHECK_SCALAR(tau_eta, "tau_eta", R_NONNEGATIVE)
    CHECK_SCALAR(tau_m, "tau_m", R_NONNEGATIVE)
    CHECK_VEC(Tm_hat, "Tm_hat", R_NONNEGATIVE)
    CHECK_SCALAR(tau_lead, "tau_lead", R_NONNEGATIVE)
    CHECK_SCALAR(Q_g_order_power, "Q_g_order_power", R_NONNEGATIVE)
    CHECK_VEC(D_hat0, "D_hat0", R_FINITE)
    CHECK_VEC(C_hat0, "C_hat0", R_FINITE)
    CHECK_VEC(g_hat0, "g_hat0", R_FINITE)
    CHECK_VEC(eta_hat0, "eta_hat0", R_FINITE)
    if (p->ref_kind < FAT_REF_SINUSOID || p->ref_kind > FAT_REF_EXTERNAL)
        return bad(msg, len, "reference.kind", -1, p->ref_kind,
                   "must be one of the codes 1 (sinusoid), 2 (quintic), 3 (external)");
    CHECK_VEC(ref_offset, "reference.offset", R_FINITE)
    CHECK_VEC(ref_amplitude, "reference.amplitude", R_FINITE)
    CHECK_VEC(ref_frequency, "reference.frequency", R_NONNEGATIVE)
    CHECK_VEC(ref_q0, "reference.q0", R_FINITE)
    CHECK_VEC(ref_q1, "reference.q1", R_FINITE)
    CHECK_SCALAR(ref_t0, "reference.t0", R_NONNEGATIVE)
    CHECK_SCALAR(ref_t1, "reference.t1", R_POSITIVE)
    for (j = 0; j < p->n; ++j) {
        double prod = p->K_D[j] * p->Kb_hat[j] * p->alpha[j];
        if (!(p->K_D[j] > 0 && prod > 0.25)) {
            if (msg && len)
                snprintf(msg, len, "K_D*Kb_hat*alpha = %.17g: violates condition (28) of the paper (K_D > 0 and "
                         "K_D*Kb_hat*alpha > 0.25, i.e. P of eq. (27) positive definite): joint %d", prod, j + 1);
            return FAT_E_PARAM;
        }
    }
    for (j = 0; j < p->n; ++j)
        if (p->tau_eta == 0.0 && p->Tm_hat[j] > 0)
            return bad(msg, len, "Tm_hat", j, p->Tm_hat[j], "needs the eta observer (tau_eta > 0): the nominal motor "
                       "model without the observer's compensation is not a design of docs/derivation.md");
    if (p->ref_kind == FAT_REF_QUINTIC && !(p->ref_t1 - p->ref_t0 > 0))
        return bad(msg, len, "reference.t1", -1, p->ref_t1, "must be > reference.t0");
    return FAT_OK;
}

/* ------------------------------------------------------------------ set-up */
void fat_init(fat_ctrl *c, const fat_params *p)
{
    int n = p->n, j, col, b;
    memset(c, 0, sizeof *c);
    c->p = *p;
    c->has_sigma = 0;
    for (j = 0; j < n; ++j) {
        c->r_inv[j] = 1.0 / p->r[j];
        for (col = 0; col < 2 * n + 2; ++col) {
            double q, s;
            if (col < n) {
                q = p->Q_D[j];
                s = p->sigma_D[j];
            } else if (col < 2 * n) {
                q = p->Q_C[j];
                s = p->sigma_C[j];
            } else if (col == 2 * n) {
                q = p->Q_g[j];
                s = p->sigma_g[j];
            } else {
                q = p->Q_eta[j];
                s = p->sigma_eta[j];
            }
            c->inv_q[j][col] = 1.0 / q;
            c->sigma[j][col] = s;
            if (s != 0.0)
                c->has_sigma = 1;
        }
        for (b = 0; b < p->beta; ++b) {  /* Q_g / k^p, k = (b + 1) / 2 the harmonic order (k = 0 keeps Q_g) */
            int order = (b + 1) / 2;
            double kk = order > 1 ? (double)order : 1.0;
            c->inv_q_g[j][b] = p->Q_g_order_power > 0.0 ? 1.0 / (p->Q_g[j] / pow(kk, p->Q_g_order_power))
                                                        : c->inv_q[j][2 * n];
        }
        c->ref_w[j] = 2.0 * PI * p->ref_frequency[j];
        c->ref_neg_a_w[j] = -p->ref_amplitude[j] * c->ref_w[j];
        c->ref_a_w_w[j] = p->ref_amplitude[j] * c->ref_w[j] * c->ref_w[j];
    }
    for (b = 0; b < p->beta; ++b) {
        c->kw[b] = (double)((b + 1) / 2) * p->omega;
        c->phase[b] = (b % 2 == 1) ? 0.0 : 0.5 * PI;
    }
    fat_reset(c);
}

void fat_reset(fat_ctrl *c)
{
    int n = c->p.n, j;
    c->k = 0;
    memset(c->W, 0, sizeof c->W);
    memset(c->theta_prev, 0, sizeof c->theta_prev);
    memset(c->dtheta_est, 0, sizeof c->dtheta_est);
    memset(c->theta_md_prev, 0, sizeof c->theta_md_prev);
    memset(c->dtheta_md, 0, sizeof c->dtheta_md);
    memset(c->last, 0, sizeof c->last);
    memset(c->D_hat, 0, sizeof c->D_hat);
    memset(c->C_hat, 0, sizeof c->C_hat);
    memset(c->obs, 0, sizeof c->obs);
    for (j = 0; j < n; ++j) {
        c->W[j][j][0] = c->p.D_hat0[j];
        c->W[j][n + j][0] = c->p.C_hat0[j];
        c->W[j][2 * n][0] = c->p.g_hat0[j];
        c->W[j][2 * n + 1][0] = c->p.eta_hat0[j];
    }
}

/* ------------------------------------------------------------------ pure pieces */
/* Built-in reference theta_d(t) and its derivatives (fjedr.reference). */
static void reference(const fat_ctrl *c, double t, double *th, double *dth, double *ddth)
{
    const fat_params *p = &c->p;
    int j;
    if (p->ref_kind == FAT_REF_SINUSOID) {
        for (j = 0; j < p->n; ++j) {
            double wt = c->ref_w[j] * t, s = sin(wt);
            th[j] = p->ref_offset[j] - p->ref_amplitude[j] * s;
            dth[j] = c->ref_neg_a_w[j] * cos(wt);
            ddth[j] = c->ref_a_w_w[j] * s;
        }
    } else { /* quintic, rest to rest */
        double T = p->ref_t1 - p->ref_t0, s = (t - p->ref_t0) / T, P, dP, ddP;
        s = s > 0.0 ? s : 0.0;
        s = s < 1.0 ? s : 1.0;
        P = 10 * pow(s, 3) - 15 * pow(s, 4) + 6 * pow(s, 5);
        dP = (30 * pow(s, 2) - 60 * pow(s, 3) + 30 * pow(s, 4)) / T;
        ddP = (60 * s - 180 * pow(s, 2) + 120 * pow(s, 3)) / pow(T, 2);
        for (j = 0; j < p->n; ++j) {
            double d = p->ref_q1[j] - p->ref_q0[j];
            th[j] = p->ref_q0[j] + d * P;
            dth[j] = d * dP;
            ddth[j] = d * ddP;
        }
    }
}

/* Backward-Euler discretisation of s/(tau s + 1) (fjedr.differentiator). */
static double filtered_derivative(double x, double x_prev, double y_prev, double tau, double ts)
{
    return (tau * y_prev + (x - x_prev)) / (tau + ts);
}

static int all_finite(const double *x, int n)
{
    int j;
    for (j = 0; j < n; ++j)
        if (!isfinite(x[j]))
            return 0;
    return 1;
}

/* ------------------------------------------------------------------ step */
int fat_step(fat_ctrl *c, double t, const double *theta, const double *theta_m, const double *dtheta,
             const double *theta_d, const double *dtheta_d, const double *ddtheta_d, double *u,
             int *bad_input)
{
    const fat_params *p = &c->p;
    const int n = p->n, beta = p->beta, ncol = 2 * n + 2;
    const int first = c->k == 0, measured = p->velocity == FAT_VELOCITY_MEASURED, observe = p->tau_eta > 0.0;
    double thd[FAT_NMAX], dthd[FAT_NMAX], ddthd[FAT_NMAX], dth[FAT_NMAX], z[FAT_BETA_MAX];
    double est[FAT_NMAX][FAT_NCOL], e[FAT_NMAX], v[FAT_NMAX], dv[FAT_NMAX], S[FAT_NMAX];
    double thmd[FAT_NMAX], dthmd[FAT_NMAX], eth[FAT_NMAX], uu[FAT_NMAX], uc[FAT_NMAX], check;
    double obs[FAT_O_COUNT][FAT_NMAX]; /* the observer memories after this sample (committed on success) */
    const double *ra, *rw; /* regressor signals (a, w) at D_hat, C_hat: (dv, v) or (ddtheta_d, dtheta_d) */
    int j, k, b;

    if (theta_d == NULL) {
        if (p->ref_kind == FAT_REF_EXTERNAL) {
            if (bad_input)
                *bad_input = 4;
            return FAT_E_INPUT;
        }
        reference(c, t, thd, dthd, ddthd);
    } else {
        for (j = 0; j < n; ++j) {
            thd[j] = theta_d[j];
            dthd[j] = dtheta_d ? dtheta_d[j] : 0.0;
            ddthd[j] = ddtheta_d ? ddtheta_d[j] : 0.0;
        }
    }
    if (measured) {
        if (dtheta == NULL) {
            if (bad_input)
                *bad_input = 3;
            return FAT_E_INPUT;
        }
        for (j = 0; j < n; ++j)
            dth[j] = dtheta[j];
    } else {
        for (j = 0; j < n; ++j)
            dth[j] = first ? 0.0 : filtered_derivative(theta[j], c->theta_prev[j], c->dtheta_est[j], p->tau_v, p->ts);
    }

    /* basis z(t), estimates of eqs. (12), (19) */
    for (b = 0; b < beta; ++b)
        z[b] = sin(c->kw[b] * t + c->phase[b]);
    z[0] = 1.0;
    for (j = 0; j < n; ++j)
        for (k = 0; k < ncol; ++k) {
            double s = 0.0;
            for (b = 0; b < beta; ++b)
                s += c->W[j][k][b] * z[b];
            est[j][k] = s;
        }

    /* fictitious control, eqs. (7), (13) */
    for (j = 0; j < n; ++j) {
        e[j] = theta[j] - thd[j];
        v[j] = dthd[j] - p->Lambda[j] * e[j];
        dv[j] = ddthd[j] - p->Lambda[j] * (dth[j] - dthd[j]);
        S[j] = dth[j] - v[j];
    }
    ra = p->regressor == FAT_REGRESSOR_DESIRED ? ddthd : dv;
    rw = p->regressor == FAT_REGRESSOR_DESIRED ? dthd : v;
    for (j = 0; j < n; ++j) {
        double Ddv = 0.0, Cv = 0.0;
        for (k = 0; k < n; ++k)
            Ddv += est[j][k] * ra[k];
        for (k = 0; k < n; ++k)
            Cv += est[j][n + k] * rw[k];
        thmd[j] = Ddv + Cv + est[j][2 * n] + c->r_inv[j] * theta[j] - p->K_D[j] * S[j];
    }
    /* voltage law, eq. (15); with the observer: eta_hat + eta_obs and the motor lead (eta_observer, motor_lead) */
    if (observe)
        memcpy(obs, c->obs, sizeof obs);
    check = 0.0;
    for (j = 0; j < n; ++j) {
        dthmd[j] = first ? 0.0 : filtered_derivative(thmd[j], c->theta_md_prev[j], c->dtheta_md[j], p->tau_md, p->ts);
        eth[j] = theta_m[j] - thmd[j];
        if (observe) {
            double v_m;
            if (!first) {
                const double dthm = filtered_derivative(theta_m[j], c->obs[FAT_O_THETA_M_PREV][j],
                                                        c->obs[FAT_O_DTHETA_M_EST][j], p->tau_m, p->ts);
                /* the velocity estimate of sample 0 is 0 (y_0 = 0, as for every differentiator) */
                const double ddthm = filtered_derivative(dthm, c->obs[FAT_O_DTHETA_M_EST][j],
                                                         c->obs[FAT_O_DDTHETA_M_F][j], p->tau_eta, p->ts);
                const double eps = c->obs[FAT_O_U_PREV][j] - p->Kb_hat[j] * dthm - c->obs[FAT_O_ETA_HAT_PREV][j];
                const double lowpass = (p->tau_eta * c->obs[FAT_O_LOWPASS][j] + p->ts * eps) / (p->tau_eta + p->ts);
                obs[FAT_O_DTHETA_M_EST][j] = dthm;
                obs[FAT_O_DDTHETA_M_F][j] = ddthm;
                obs[FAT_O_LOWPASS][j] = lowpass;
                obs[FAT_O_ETA_OBS][j] = lowpass - p->Kb_hat[j] * p->Tm_hat[j] * ddthm;
            }
            obs[FAT_O_THETA_M_PREV][j] = theta_m[j];
            uu[j] = p->Kb_hat[j] * (dthmd[j] - p->alpha[j] * eth[j]) + (est[j][2 * n + 1] + obs[FAT_O_ETA_OBS][j]);
            v_m = dthmd[j] - p->alpha[j] * eth[j];
            obs[FAT_O_DV_M][j] = first ? 0.0 : filtered_derivative(v_m, c->obs[FAT_O_V_M_PREV][j],
                                                                   c->obs[FAT_O_DV_M][j], p->tau_lead, p->ts);
            obs[FAT_O_V_M_PREV][j] = v_m;
            uu[j] = uu[j] + p->Kb_hat[j] * p->Tm_hat[j] * obs[FAT_O_DV_M][j];
        } else {
            uu[j] = p->Kb_hat[j] * (dthmd[j] - p->alpha[j] * eth[j]) + est[j][2 * n + 1];
        }
        check += uu[j];
    }
    if (!measured && dtheta != NULL)
        for (j = 0; j < n; ++j)
            check += dtheta[j];
    if (!isfinite(check)) {
        int which = -1;
        if (!isfinite(t))
            which = 0;
        else if (!all_finite(theta, n))
            which = 1;
        else if (!all_finite(theta_m, n))
            which = 2;
        else if (dtheta != NULL && !all_finite(dtheta, n))
            which = 3;
        else if (!all_finite(thd, n))
            which = 4;
        else if (!all_finite(dthd, n))
            which = 5;
        else if (!all_finite(ddthd, n))
            which = 6;
        if (bad_input)
            *bad_input = which;
        return which >= 0 ? FAT_E_INPUT : FAT_E_OVERFLOW;
    }
    for (j = 0; j < n; ++j) {
        double x = uu[j] > -p->u_max[j] ? uu[j] : -p->u_max[j];
        uc[j] = x < p->u_max[j] ? x : p->u_max[j];
    }

    /* update laws (corrected (25)), one explicit Euler step; hold_saturated: none for a clipped joint */
    for (j = 0; j < n; ++j)
        for (k = 0; k < ncol && !(p->hold_saturated && uc[j] != uu[j]); ++k) {
            double phi = k < n ? S[j] * ra[k] : k < 2 * n ? S[j] * rw[k - n] : k == 2 * n ? S[j] : eth[j];
            double iq = c->inv_q[j][k], sg = c->sigma[j][k];
            double *w = c->W[j][k];
            for (b = 0; b < beta; ++b) {
                double r = phi * z[b];
                if (c->has_sigma)
                    r += sg * w[b];
                r *= k == 2 * n ? c->inv_q_g[j][b] : iq;
                r = -r;
                w[b] += r * p->ts;
            }
        }

    c->k += 1;
    for (j = 0; j < n; ++j) {
        c->theta_prev[j] = theta[j];
        c->dtheta_est[j] = dth[j];
        c->theta_md_prev[j] = thmd[j];
        c->dtheta_md[j] = dthmd[j];
        c->last[L_U][j] = uc[j];
        c->last[L_E][j] = e[j];
        c->last[L_S][j] = S[j];
        c->last[L_ETH][j] = eth[j];
        c->last[L_THMD][j] = thmd[j];
        c->last[L_DTHMD][j] = dthmd[j];
        c->last[L_THD][j] = thd[j];
        c->last[L_DTH][j] = dth[j];
        c->last[L_UUNSAT][j] = uu[j];
        c->last[L_ETA][j] = est[j][2 * n + 1];
        c->last[L_G][j] = est[j][2 * n];
        for (k = 0; k < n; ++k) {
            c->D_hat[j][k] = est[j][k];
            c->C_hat[j][k] = est[j][n + k];
        }
        u[j] = uc[j];
    }
    if (observe) {
        for (j = 0; j < n; ++j) {
            obs[FAT_O_U_PREV][j] = uc[j];
            obs[FAT_O_ETA_HAT_PREV][j] = est[j][2 * n + 1];
        }
        memcpy(c->obs, obs, sizeof obs);
    }
    return FAT_OK;
}

/* ------------------------------------------------------------------ diagnostics, state */
static double block_norm(const fat_ctrl *c, int col0, int ncols)
{
    int j, k, b;
    double s = 0.0;
    for (j = 0; j < c->p.n; ++j)
        for (k = col0; k < col0 + ncols; ++k)
            for (b = 0; b < c->p.beta; ++b)
                s += c->W[j][k][b] * c->W[j][k][b];
    return sqrt(s);
}

void fat_diagnostics(const fat_ctrl *c, double *out)
{
    int n = c->p.n, i, j, k, m = 0;
    for (i = 0; i < L_COUNT; ++i) {
        for (j = 0; j < n; ++j)
            out[m++] = c->last[i][j];
        if (i == L_ETA)
            for (j = 0; j < n; ++j)
                out[m++] = c->obs[FAT_O_ETA_OBS][j];
    }
    for (j = 0; j < n; ++j)
        for (k = 0; k < n; ++k)
            out[m++] = c->D_hat[j][k];
    for (j = 0; j < n; ++j)
        for (k = 0; k < n; ++k)
            out[m++] = c->C_hat[j][k];
    out[m++] = block_norm(c, 0, n);
    out[m++] = block_norm(c, n, n);
    out[m++] = block_norm(c, 2 * n, 1);
    out[m++] = block_norm(c, 2 * n + 1, 1);
}

size_t fat_state_size(int n, int beta)
{
    return 5 + (size_t)n * (2 * n + 2) * beta + 4 * (size_t)n + L_COUNT * (size_t)n + 2 * (size_t)n * n +
           FAT_O_COUNT * (size_t)n;
}

/* Copy the state to (dir = 0) or from (dir = 1) buf, starting after the 5 header doubles. */
static void state_io(fat_ctrl *c, double *buf, int dir)
{
    int n = c->p.n, beta = c->p.beta, i, j, k, b;
    size_t m = 5;
#define IO(x) do { if (dir) (x) = buf[m]; else buf[m] = (x); ++m; } while (0)
    for (j = 0; j < n; ++j)
        for (k = 0; k < 2 * n + 2; ++k)
            for (b = 0; b < beta; ++b)
                IO(c->W[j][k][b]);
    for (j = 0; j < n; ++j) IO(c->theta_prev[j]);
    for (j = 0; j < n; ++j) IO(c->dtheta_est[j]);
    for (j = 0; j < n; ++j) IO(c->theta_md_prev[j]);
    for (j = 0; j < n; ++j) IO(c->dtheta_md[j]);
    for (i = 0; i < L_COUNT; ++i)
        for (j = 0; j < n; ++j) IO(c->last[i][j]);
    for (j = 0; j < n; ++j)
        for (k = 0; k < n; ++k) IO(c->D_hat[j][k]);
    for (j = 0; j < n; ++j)
        for (k = 0; k < n; ++k) IO(c->C_hat[j][k]);
    /* observer memories: written always (zeros without the observer), read back only by a controller using them */
    for (i = 0; i < FAT_O_COUNT; ++i)
        for (j = 0; j < n; ++j) {
            if (dir == 0)
                buf[m] = c->obs[i][j];
            else if (c->p.tau_eta > 0.0)
                c->obs[i][j] = buf[m];
            ++m;
        }
#undef IO
}

void fat_get_state(const fat_ctrl *c, double *buf)
{
    buf[0] = FAT_STATE_VERSION(&c->p);
    buf[1] = c->p.n;
    buf[2] = c->p.beta;
    buf[3] = c->p.ts;
    buf[4] = (double)c->k;
    state_io((fat_ctrl *)c, buf, 0);
}

int fat_set_state(fat_ctrl *c, const double *buf, size_t len)
{
    if (len != fat_state_size(c->p.n, c->p.beta) || buf[0] != FAT_STATE_VERSION(&c->p) || buf[1] != c->p.n ||
        buf[2] != c->p.beta || buf[3] != c->p.ts || !(buf[4] >= 0) || buf[4] != floor(buf[4]))
        return FAT_E_STATE;
    c->k = (long long)buf[4];
    state_io(c, (double *)buf, 1);
    return FAT_OK;
}

int fat_step_io(fat_ctrl *c, double t, const double *in, double *out, int *bad_input)
{
    int n = c->p.n, ext = c->p.ref_kind == FAT_REF_EXTERNAL, i, rc;
    for (i = 0; i < 6 * n; ++i)
        if (!isfinite(in[i])) {
            if (bad_input)
                *bad_input = FAT_IO_BAD + i;
            return FAT_E_INPUT;
        }
    rc = fat_step(c, t, in, in + n, c->p.velocity == FAT_VELOCITY_MEASURED ? in + 2 * n : NULL,
                      ext ? in + 3 * n : NULL, ext ? in + 4 * n : NULL, ext ? in + 5 * n : NULL, out, bad_input);
    if (rc == FAT_OK)
        fat_diagnostics(c, out);
    return rc;
}

size_t fat_params_size(void) { return sizeof(fat_params); }
size_t fat_ctrl_size(void) { return sizeof(fat_ctrl); }
