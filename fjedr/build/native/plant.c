/* plant.c - the FJEDR plant in C99 (see plant.h): eqs. (1)-(4), ETDRK4 over an interval,
 * sensors and disturbances.  The arithmetic follows fjedr.plant / fjedr.integrate step by
 * step (same formulas, same order of operations where it matters), so a run agrees with the
 * Python plant to rounding (<= 1e-12 rad over 20 s, tests/test_native_plant.py). */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "plant.h"

#if !defined(__GNUC__) || defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif

/* the small vector helpers of the URDF chain and the stage products, inlined where the compiler allows it
 * (a chain is evaluated four times per substep) */
#if defined(__GNUC__)
#define SMALL static inline __attribute__((always_inline))
#else
#define SMALL static
#endif

#define NM PLANT_NMAX
#define NX PLANT_NX
#define NA PLANT_NAUG
typedef plant_xreal xreal;
static const double TWO_PI = 6.283185307179586;   /* 2 * math.pi */

size_t plant_params_size(void) { return sizeof(plant_params); }
size_t plant_model_size(void) { return sizeof(plant_model); }

/* ------------------------------------------------------------------ parameters */
void plant_default_params(plant_params *p, int kind)
{
    int j;
    memset(p, 0, sizeof *p);
    p->kind = kind;
    p->n = kind == PLANT_PLANAR_2LINK ? 2 : 1;
    p->m = p->m1 = p->m2 = p->l1 = 1.0;
    p->lc = p->lc1 = p->lc2 = 0.5;
    p->I = p->I1 = p->I2 = 0.1;
    p->g0 = 9.81;
    for (j = 0; j < NM; ++j) {   /* URDF chain: a rod of 1 kg hanging 0.5 m below each joint, axes along y */
        p->urdf_R[j][0] = p->urdf_R[j][4] = p->urdf_R[j][8] = 1.0;
        p->urdf_p[j][2] = j ? -1.0 : 0.0;
        p->urdf_axis[j][1] = 1.0;
        p->urdf_mass[j] = 1.0;
        p->urdf_com[j][2] = -0.5;
        p->urdf_I[j][0] = p->urdf_I[j][4] = p->urdf_I[j][8] = 0.1;
    }
    for (j = 0; j < NM; ++j) {
        p->K[j] = p->J[j] = p->B[j] = p->r[j] = p->Km[j] = p->Kb[j] = p->La[j] = p->Ra[j] = 1.0;
        p->u_max[j] = 10.0;
    }
    p->meas_seed = p->dist_seed = 1;
    p->dist_kind = PLANT_DIST_NONE;
    p->dist_frequency = 1.0;
    p->substep_per_period = 1.0 / 40.0;
}

static int fail(char *msg, size_t len, const char *key, double v, const char *rule)
{
    if (msg && len)
        snprintf(msg, len, "%s = %.17g: %s", key, v, rule);
    return PLANT_E_PARAM;
}

#define RULE_POS(key, v) do { if (!(isfinite(v) && (v) > 0)) return fail(msg, len, key, v, "must be > 0"); } while (0)
#define RULE_NONNEG(key, v) do { if (!(isfinite(v) && (v) >= 0)) return fail(msg, len, key, v, "must be >= 0"); } while (0)
#define RULE_FIN(key, v) do { if (!isfinite(v)) return fail(msg, len, key, v, "must be a finite number"); } while (0)

int plant_check(const plant_params *p, char *msg, size_t len)
{
    int j;
    char key[64];
    if (p->kind == PLANT_SINGLE_LINK) {
        if (p->n != 1)
            return fail(msg, len, "n", p->n, "rigid.kind = 'single_link' has 1 joint(s)");
        RULE_POS("rigid.m", p->m);
        RULE_NONNEG("rigid.lc", p->lc);
        RULE_NONNEG("rigid.I", p->I);
        if (!(p->I + p->m * (p->lc * p->lc) > 0 && isfinite(p->I + p->m * (p->lc * p->lc))))
            return fail(msg, len, "rigid.I", p->I, "the link inertia about the axis I + m lc^2 must be > 0 and finite");
    } else if (p->kind == PLANT_PLANAR_2LINK) {
        if (p->n != 2)
            return fail(msg, len, "n", p->n, "rigid.kind = 'planar_2link' has 2 joint(s)");
        if (NM < 2)
            return fail(msg, len, "n", p->n, "this build has PLANT_NMAX < 2");
        RULE_POS("rigid.m1", p->m1);
        RULE_POS("rigid.m2", p->m2);
        RULE_POS("rigid.l1", p->l1);
        RULE_NONNEG("rigid.lc1", p->lc1);
        RULE_NONNEG("rigid.lc2", p->lc2);
        RULE_POS("rigid.I1", p->I1);
        RULE_POS("rigid.I2", p->I2);
    } else if (p->kind == PLANT_URDF) {
        int k;
        if (p->n < 1 || p->n > NM)
            return fail(msg, len, "n", p->n, "a URDF chain of this build has 1 to PLANT_NMAX joints");
        for (j = 0; j < p->n; ++j) {
            double an = 0.0;
#define TABLE(name, count) do { for (k = 0; k < count; ++k) { snprintf(key, sizeof key, "rigid." #name "[%d][%d]", \
                                j + 1, k + 1); RULE_FIN(key, p->name[j][k]); } } while (0)
            TABLE(urdf_R, 9); TABLE(urdf_p, 3); TABLE(urdf_axis, 3); TABLE(urdf_com, 3); TABLE(urdf_I, 9);
#undef TABLE
            snprintf(key, sizeof key, "rigid.urdf_mass[%d]", j + 1);
            RULE_NONNEG(key, p->urdf_mass[j]);
            for (k = 0; k < 3; ++k)
                an += p->urdf_axis[j][k] * p->urdf_axis[j][k];
            if (!(fabs(an - 1.0) <= 1e-12)) {
                snprintf(key, sizeof key, "rigid.urdf_axis[%d]", j + 1);
                return fail(msg, len, key, sqrt(an), "the joint axis must be a unit vector (this is its length)");
            }
        }
    } else {
        return fail(msg, len, "rigid.kind", p->kind, "must be 1 (single_link), 2 (planar_2link) or 3 (urdf)");
    }
    RULE_NONNEG("rigid.g0", p->g0);
    for (j = 0; j < p->n; ++j) {
#define JOINT(name, RULE) do { snprintf(key, sizeof key, "joint." #name "[%d]", j + 1); RULE(key, p->name[j]); } while (0)
        JOINT(K, RULE_POS); JOINT(J, RULE_POS); JOINT(B, RULE_NONNEG); JOINT(r, RULE_POS); JOINT(Km, RULE_POS);
        JOINT(Kb, RULE_POS); JOINT(La, RULE_POS); JOINT(Ra, RULE_POS); JOINT(u_max, RULE_POS);
#undef JOINT
    }
    RULE_NONNEG("measurement.noise_std", p->noise_std);
    RULE_NONNEG("measurement.quantum", p->quantum);
    RULE_NONNEG("measurement.quantum_m", p->quantum_m);
    if (p->meas_seed < 1)
        return fail(msg, len, "measurement.seed", (double)p->meas_seed, "must be an integer >= 1");
    if (p->dist_kind < PLANT_DIST_NONE || p->dist_kind > PLANT_DIST_NOISE)
        return fail(msg, len, "disturbance.kind", p->dist_kind, "must be one of the codes 1 (none), 2 (constant), "
                    "3 (sinusoid), 4 (step), 5 (noise)");
    RULE_FIN("disturbance.amplitude", p->dist_amplitude);
    RULE_NONNEG("disturbance.frequency", p->dist_frequency);
    RULE_NONNEG("disturbance.t0", p->dist_t0);
    if (p->dist_seed < 1)
        return fail(msg, len, "disturbance.seed", (double)p->dist_seed, "must be an integer >= 1");
    RULE_POS("substep_per_period", p->substep_per_period);
    return PLANT_OK;
}

/* ------------------------------------------------------------------ URDF serial chain, eq. (1) */
/* Spatial vectors in the world frame at the world origin, Pinocchio's order: motion (linear v,
 * angular w), force (linear f, moment n about the origin).  A link's spatial inertia is held as its
 * mass, first moment mc = mass * centre of mass and rotational inertia Io about the origin; the
 * inertias of links i..n-1 (the composite, CRBA) add entry by entry. */
typedef struct chain_inertia { double mass, mc[3], Io[9]; } chain_inertia;

typedef struct chain_state {
    int n;
    double S[NM][6];          /* joint axes as motion vectors */
    chain_inertia Y[NM];      /* link inertias */
    chain_inertia Yc[NM];     /* composite inertias of links i..n-1 */
    double step[NM][3];       /* joint origin minus the previous one (the world origin for joint 0) */
    double lever[NM][3];      /* centre of mass of link i minus joint origin i */
} chain_state;

SMALL void cross3(const double *a, const double *b, double *c)
{
    c[0] = a[1] * b[2] - a[2] * b[1];
    c[1] = a[2] * b[0] - a[0] * b[2];
    c[2] = a[0] * b[1] - a[1] * b[0];
}

/* C = A B (3 x 3, row-major); Bt: B transposed. */
SMALL void mul33(const double *A, const double *B, int Bt, double *C)
{
    int i, j;
    for (i = 0; i < 3; ++i)
        for (j = 0; j < 3; ++j) {
            double b0 = Bt ? B[j * 3] : B[j], b1 = Bt ? B[j * 3 + 1] : B[3 + j], b2 = Bt ? B[j * 3 + 2] : B[6 + j];
            C[i * 3 + j] = A[i * 3] * b0 + A[i * 3 + 1] * b1 + A[i * 3 + 2] * b2;
        }
}

SMALL void mul3v(const double *A, const double *v, double *out)
{
    int i;
    for (i = 0; i < 3; ++i)
        out[i] = A[i * 3] * v[0] + A[i * 3 + 1] * v[1] + A[i * 3 + 2] * v[2];
}

/* Rotation by q about the unit axis a (Rodrigues); exactly 1 on the diagonal entry of a coordinate axis. */
static void axis_rotation(const double *a, double q, double *R)
{
    double s = sin(q), c = cos(q), t = 1.0 - c;
    int k;
    R[0] = c + t * (a[0] * a[0]); R[1] = t * (a[0] * a[1]) - s * a[2]; R[2] = t * (a[0] * a[2]) + s * a[1];
    R[3] = t * (a[0] * a[1]) + s * a[2]; R[4] = c + t * (a[1] * a[1]); R[5] = t * (a[1] * a[2]) - s * a[0];
    R[6] = t * (a[0] * a[2]) - s * a[1]; R[7] = t * (a[1] * a[2]) + s * a[0]; R[8] = c + t * (a[2] * a[2]);
    for (k = 0; k < 3; ++k)
        if (a[k] * a[k] == 1.0)
            R[4 * k] = 1.0;
}

/* Y m: the force of the inertia Y moving with m (f = mass v - mc x w, n = mc x v + Io w). */
SMALL void inertia_act(const chain_inertia *Y, const double *m, double *f)
{
    double a[3], b[3], Iw[3];
    int k;
    cross3(Y->mc, m + 3, a);
    cross3(Y->mc, m, b);
    mul3v(Y->Io, m + 3, Iw);
    for (k = 0; k < 3; ++k) {
        f[k] = Y->mass * m[k] - a[k];
        f[3 + k] = b[k] + Iw[k];
    }
}

/* v x m (motion cross motion) and v x* f (motion cross force). */
SMALL void motion_cross(const double *v, const double *m, double *out)
{
    double a[3], b[3];
    int k;
    cross3(v + 3, m, a);
    cross3(v, m + 3, b);
    for (k = 0; k < 3; ++k)
        out[k] = a[k] + b[k];
    cross3(v + 3, m + 3, out + 3);
}

SMALL void force_cross(const double *v, const double *f, double *out)
{
    double a[3], b[3];
    int k;
    cross3(v + 3, f, out);
    cross3(v, f, a);
    cross3(v + 3, f + 3, b);
    for (k = 0; k < 3; ++k)
        out[3 + k] = a[k] + b[k];
}

SMALL double dot6(const double *m, const double *f)
{
    return m[0] * f[0] + m[1] * f[1] + m[2] * f[2] + m[3] * f[3] + m[4] * f[4] + m[5] * f[5];
}

/* The shape flags of joint i of the tables p (plant_model.axis_k, axis_sign, R0_identity, I_diagonal). */
static void chain_shape(plant_model *m, int i)
{
    const plant_params *p = &m->p;
    const double *a = p->urdf_axis[i], *R0 = p->urdf_R[i], *I = p->urdf_I[i];
    int k;
    m->axis_k[i] = -1;
    m->axis_sign[i] = 1.0;
    for (k = 0; k < 3; ++k)
        if ((a[k] == 1.0 || a[k] == -1.0) && a[(k + 1) % 3] == 0.0 && a[(k + 2) % 3] == 0.0) {
            m->axis_k[i] = k;
            m->axis_sign[i] = a[k];
        }
    m->R0_identity[i] = R0[0] == 1.0 && R0[4] == 1.0 && R0[8] == 1.0 && R0[1] == 0.0 && R0[2] == 0.0 &&
                        R0[3] == 0.0 && R0[5] == 0.0 && R0[6] == 0.0 && R0[7] == 0.0;
    m->I_diagonal[i] = I[1] == 0.0 && I[2] == 0.0 && I[3] == 0.0 && I[5] == 0.0 && I[6] == 0.0 && I[7] == 0.0;
}

/* R = T Rq(q) for joint i: Rodrigues' rotation, or for an axis +-e_k the turn of the other two columns of T
 * (the same numbers: the products with the zeros and the one of Rq left out). */
static void joint_turn(const plant_model *m, int i, const double *T, double q, double *R)
{
    const int k = m->axis_k[i];
    if (k < 0) {
        double Rq[9];
        axis_rotation(m->p.urdf_axis[i], q, Rq);
        mul33(T, Rq, 0, R);
    } else {
        const int k1 = (k + 1) % 3, k2 = (k + 2) % 3;
        const double c = cos(q), s = sin(q) * m->axis_sign[i];
        int r;
        for (r = 0; r < 3; ++r) {
            R[r * 3 + k] = T[r * 3 + k];
            R[r * 3 + k1] = T[r * 3 + k1] * c + T[r * 3 + k2] * s;
            R[r * 3 + k2] = T[r * 3 + k1] * -s + T[r * 3 + k2] * c;
        }
    }
}

/* Forward kinematics at theta: the axes S and the link and composite inertias in the world frame. */
static void chain_kinematics(const plant_model *m, const double *th, chain_state *cs)
{
    const plant_params *p = &m->p;
    double R[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1}, pos[3] = {0, 0, 0}, T[9], w[3], c[3], Iw[9];
    int n = m->n, i, k;
    cs->n = n;
    for (i = 0; i < n; ++i) {
        chain_inertia *Y = &cs->Y[i];
        const int ak = m->axis_k[i];
        double cc;
        mul3v(R, p->urdf_p[i], cs->step[i]);
        for (k = 0; k < 3; ++k)
            pos[k] = pos[k] + cs->step[i][k];
        if (m->R0_identity[i])                 /* the joint frame at zero angle */
            memcpy(T, R, sizeof T);
        else
            mul33(R, p->urdf_R[i], 0, T);
        if (ak < 0)                            /* its axis in the world */
            mul3v(T, p->urdf_axis[i], w);
        else
            for (k = 0; k < 3; ++k)
                w[k] = m->axis_sign[i] == 1.0 ? T[k * 3 + ak] : -T[k * 3 + ak];
        joint_turn(m, i, T, th[i], R);         /* the link frame */
        cross3(pos, w, cs->S[i]);
        for (k = 0; k < 3; ++k)
            cs->S[i][3 + k] = w[k];
        mul3v(R, p->urdf_com[i], cs->lever[i]);
        for (k = 0; k < 3; ++k)
            c[k] = pos[k] + cs->lever[i][k];
        if (m->I_diagonal[i])
            for (k = 0; k < 9; ++k)
                T[k] = R[k] * p->urdf_I[i][4 * (k % 3)];
        else
            mul33(R, p->urdf_I[i], 0, T);
        mul33(T, R, 1, Iw);                    /* R I R^T */
        Y->mass = p->urdf_mass[i];
        cc = c[0] * c[0] + c[1] * c[1] + c[2] * c[2];
        for (k = 0; k < 3; ++k)
            Y->mc[k] = Y->mass * c[k];
        for (k = 0; k < 9; ++k)   /* parallel axes: Io = Iw + mass (|c|^2 1 - c c^T) */
            Y->Io[k] = Iw[k] + Y->mass * ((k % 4 == 0 ? cc : 0.0) - c[k / 3] * c[k % 3]);
    }
    for (i = n - 1; i >= 0; --i) {
        cs->Yc[i] = cs->Y[i];
        if (i < n - 1) {
            cs->Yc[i].mass += cs->Yc[i + 1].mass;
            for (k = 0; k < 3; ++k)
                cs->Yc[i].mc[k] += cs->Yc[i + 1].mc[k];
            for (k = 0; k < 9; ++k)
                cs->Yc[i].Io[k] += cs->Yc[i + 1].Io[k];
        }
    }
}

/* D(theta) (composite rigid bodies): D_ij = S_i . (Yc_max(i,j) S_j). */
static void chain_D(const chain_state *cs, double *D)
{
    int n = cs->n, i, j;
    double f[6];
    for (j = 0; j < n; ++j) {
        inertia_act(&cs->Yc[j], cs->S[j], f);
        for (i = 0; i <= j; ++i)
            D[i * n + j] = D[j * n + i] = dot6(cs->S[i], f);
    }
}

/* g(theta): g_i = -w_i . (h_i x gravity), h_i = sum_{k >= i} m_k (c_k - o_i) the first moment of links i..n-1
 * about joint origin i, built from the relative vectors (joint to joint, joint to centre of mass) so that a
 * small lever is not the difference of two large positions; gravity g0 along -z. */
static void chain_g(const chain_state *cs, double g0, double *g)
{
    const double grav[3] = {0.0, 0.0, -g0};
    double h[3] = {0.0, 0.0, 0.0}, M = 0.0, t[3];
    int i, k;
    for (i = cs->n - 1; i >= 0; --i) {
        const double m = cs->Y[i].mass;
        for (k = 0; k < 3; ++k)   /* h_i = m_i lever_i + h_{i+1} + M_{i+1} step_{i+1} */
            h[k] = m * cs->lever[i][k] + (h[k] + (i < cs->n - 1 ? M * cs->step[i + 1][k] : 0.0));
        M = M + m;
        cross3(h, grav, t);
        g[i] = -(cs->S[i][3] * t[0] + cs->S[i][4] * t[1] + cs->S[i][5] * t[2]);
    }
}

/* C(theta, dtheta) dtheta by the recursive Newton-Euler algorithm without gravity. */
static void chain_Cdq(const chain_state *cs, const double *dq, double *out)
{
    int n = cs->n, i, k;
    double v[6] = {0, 0, 0, 0, 0, 0}, a[6] = {0, 0, 0, 0, 0, 0}, dS[6], f[NM][6], h[6], t[6];
    for (i = 0; i < n; ++i) {
        for (k = 0; k < 6; ++k)
            v[k] = v[k] + cs->S[i][k] * dq[i];
        motion_cross(v, cs->S[i], dS);
        for (k = 0; k < 6; ++k)
            a[k] = a[k] + dS[k] * dq[i];
        inertia_act(&cs->Y[i], a, f[i]);
        inertia_act(&cs->Y[i], v, h);
        force_cross(v, h, t);
        for (k = 0; k < 6; ++k)
            f[i][k] = f[i][k] + t[k];
    }
    for (i = n - 1; i >= 0; --i) {
        if (i < n - 1)
            for (k = 0; k < 6; ++k)
                f[i][k] = f[i][k] + f[i + 1][k];
        out[i] = dot6(cs->S[i], f[i]);
    }
}

/* The Coriolis matrix of Pinocchio's computeCoriolisMatrix: C_ij = S_i . (Yc_k dS_j + sum_{l >= k} B_l S_j),
 * k = max(i, j), dS_j = v_j x S_j, B_l m = (v_l x* (Y_l m) - Y_l (v_l x m) + m x* (Y_l v_l)) / 2, so that
 * C dtheta is the Newton-Euler term and dD/dt - 2 C is skew-symmetric. */
static void chain_C(const chain_state *cs, const double *dq, double *C)
{
    int n = cs->n, i, j, k, l, e;
    double v[NM][6], dS[NM][6], h[NM][6], acc[6], f[6], a[6], b[6], t[6];
    for (i = 0; i < n; ++i) {
        for (e = 0; e < 6; ++e)
            v[i][e] = (i ? v[i - 1][e] : 0.0) + cs->S[i][e] * dq[i];
        motion_cross(v[i], cs->S[i], dS[i]);
        inertia_act(&cs->Y[i], v[i], h[i]);
    }
    for (i = 0; i < n; ++i)
        for (j = 0; j < n; ++j) {
            k = i > j ? i : j;
            inertia_act(&cs->Yc[k], dS[j], acc);
            for (l = k; l < n; ++l) {
                inertia_act(&cs->Y[l], cs->S[j], f);
                force_cross(v[l], f, a);
                motion_cross(v[l], cs->S[j], t);
                inertia_act(&cs->Y[l], t, b);
                force_cross(cs->S[j], h[l], t);
                for (e = 0; e < 6; ++e)
                    acc[e] = acc[e] + 0.5 * ((a[e] - b[e]) + t[e]);
            }
            C[i * n + j] = dot6(cs->S[i], acc);
        }
}

/* Gravity potential (J) of the chain at theta: g0 times the height of the centre of mass times the mass. */
static double chain_potential(const chain_state *cs, double g0)
{
    return g0 * cs->Yc[0].mc[2];
}

/* Solve D x = b (n x n, D and b overwritten, x in b) as LAPACK's dgesv does: LU with partial pivoting
 * (the first largest pivot, the column scaled by its reciprocal), then forward and back substitution. */
static void solve_lu(double *D, double *b, int n)
{
    int i, j, k;
    for (k = 0; k < n; ++k) {
        int p = k;
        double mx = fabs(D[k * n + k]), r;
        for (i = k + 1; i < n; ++i)
            if (fabs(D[i * n + k]) > mx) {
                mx = fabs(D[i * n + k]);
                p = i;
            }
        if (p != k) {
            for (j = 0; j < n; ++j) {
                double t = D[k * n + j]; D[k * n + j] = D[p * n + j]; D[p * n + j] = t;
            }
            r = b[k]; b[k] = b[p]; b[p] = r;
        }
        r = 1.0 / D[k * n + k];
        for (i = k + 1; i < n; ++i)
            D[i * n + k] = D[i * n + k] * r;
        for (i = k + 1; i < n; ++i)
            for (j = k + 1; j < n; ++j)
                D[i * n + j] = D[i * n + j] - D[i * n + k] * D[k * n + j];
    }
    for (k = 0; k < n; ++k)
        for (i = k + 1; i < n; ++i)
            b[i] = b[i] - b[k] * D[i * n + k];
    for (k = n - 1; k >= 0; --k) {
        b[k] = b[k] / D[k * n + k];
        for (i = 0; i < k; ++i)
            b[i] = b[i] - b[k] * D[i * n + k];
    }
}

/* 1 if the symmetric n x n matrix D is finite and positive definite (Cholesky). */
static int positive_definite(const double *D, int n)
{
    double L[NM * NM];
    int i, j, k;
    for (j = 0; j < n; ++j) {
        double d = D[j * n + j];
        for (k = 0; k < j; ++k)
            d -= L[j * n + k] * L[j * n + k];
        if (!(d > 0.0 && isfinite(d)))
            return 0;
        L[j * n + j] = sqrt(d);
        for (i = j + 1; i < n; ++i) {
            double v = D[i * n + j];
            for (k = 0; k < j; ++k)
                v -= L[i * n + k] * L[j * n + k];
            L[i * n + j] = v / L[j * n + j];
            if (!isfinite(L[i * n + j]))
                return 0;
        }
    }
    return 1;
}

/* ddtheta of eq. (1) for a URDF chain: solve D ddtheta = (tau - C dtheta) - g. */
static void chain_acceleration(const plant_model *m, const double *th, const double *dth, const double *tau,
                               double *dd)
{
    chain_state cs;
    double D[NM * NM], cq[NM], g[NM];
    int n = m->n, i;
    chain_kinematics(m, th, &cs);
    chain_D(&cs, D);
    chain_Cdq(&cs, dth, cq);
    chain_g(&cs, m->p.g0, g);
    for (i = 0; i < n; ++i)
        dd[i] = (tau[i] - cq[i]) - g[i];
    if (n == 1)
        dd[0] = dd[0] / D[0];
    else
        solve_lu(D, dd, n);
}

/* ------------------------------------------------------------------ rigid body, eq. (1) */
/* ddtheta of eq. (1) for spring torque tau (fjedr.plant.Plant.link_acceleration). */
static void link_acceleration(const plant_model *m, const double *th, const double *dth, const double *tau,
                              double *dd)
{
    if (m->p.kind == PLANT_SINGLE_LINK) {
        dd[0] = (tau[0] - m->mgl * sin(th[0])) / m->D0;
    } else if (m->p.kind == PLANT_URDF) {
        chain_acceleration(m, th, dth, tau, dd);
    } else {
        /* rhs = tau - C(theta, dtheta) dtheta - g(theta); solve D dd = rhs (LU, partial pivoting) */
        double c2 = m->b2 * cos(th[1]), h = m->b2 * sin(th[1]), s12 = sin(th[0] + th[1]);
        double D00 = m->a2 + 2 * c2, D01 = m->d2 + c2, D10 = m->d2 + c2, D11 = m->d2;
        double C00 = h * -dth[1], C01 = h * -(dth[0] + dth[1]), C10 = h * dth[0], C11 = h * 0.0;
        double r0 = tau[0] - (C00 * dth[0] + C01 * dth[1]) - (m->g1 * sin(th[0]) + m->g2 * s12);
        double r1 = tau[1] - (C10 * dth[0] + C11 * dth[1]) - m->g2 * s12;
        double l, u11, x1;
        if (fabs(D10) > fabs(D00)) {   /* swap rows */
            double t;
            t = D00; D00 = D10; D10 = t;
            t = D01; D01 = D11; D11 = t;
            t = r0; r0 = r1; r1 = t;
        }
        l = D10 * (1.0 / D00);
        u11 = D11 - l * D01;
        r1 = r1 - l * r0;
        x1 = r1 / u11;
        dd[1] = x1;
        dd[0] = (r0 - x1 * D01) / D00;
    }
}

/* The part of the single link's acceleration that is nonlinear at rest: m g0 lc (theta - sin theta) / D. */
static double nonlinear_single(const plant_model *m, double th) { return m->mgl_D * (th - sin(th)); }

/* accel(y) of fjedr.integrate.linear_part: y = [theta, dtheta, theta_m] (3n). */
static void accel_for_jacobian(const plant_model *m, const double *y, double *out)
{
    int n = m->n, i;
    double tau[NM];
    for (i = 0; i < n; ++i)
        tau[i] = m->p.K[i] * (m->p.r[i] * y[2 * n + i] - y[i]);
    link_acceleration(m, y, y + n, tau, out);
    if (m->p.kind == PLANT_SINGLE_LINK)
        out[0] = out[0] - nonlinear_single(m, y[0]);
}

/* ------------------------------------------------------------------ small dense linear algebra */
/* C (r x c) = A (r x k) B (k x c), all row-major with leading dimensions lda, ldb, ldc. */
static void matmul(const xreal *A, int lda, const xreal *B, int ldb, xreal *C, int ldc, int r, int k, int c)
{
    int i, j, q;
    for (i = 0; i < r; ++i)
        for (j = 0; j < c; ++j) {
            xreal s = 0.0;
            for (q = 0; q < k; ++q)
                s += A[i * lda + q] * B[q * ldb + j];
            C[i * ldc + j] = s;
        }
}

/* LU with partial pivoting of the N x N matrix a, then solve a X = b (N x N) in place of b.  0 if singular. */
static int lu_solve(xreal *a, xreal *b, int N, int *piv)
{
    int i, j, k;
    for (k = 0; k < N; ++k) {
        int p = k;
        xreal mx = fabsl(a[k * N + k]);
        for (i = k + 1; i < N; ++i)
            if (fabsl(a[i * N + k]) > mx) {
                mx = fabsl(a[i * N + k]);
                p = i;
            }
        if (mx == 0.0)
            return 0;
        piv[k] = p;
        if (p != k)
            for (j = 0; j < N; ++j) {
                xreal t = a[k * N + j]; a[k * N + j] = a[p * N + j]; a[p * N + j] = t;
                t = b[k * N + j]; b[k * N + j] = b[p * N + j]; b[p * N + j] = t;
            }
        for (i = k + 1; i < N; ++i) {
            xreal l = a[i * N + k] / a[k * N + k];
            a[i * N + k] = l;
            for (j = k + 1; j < N; ++j)
                a[i * N + j] -= l * a[k * N + j];
            for (j = 0; j < N; ++j)
                b[i * N + j] -= l * b[k * N + j];
        }
    }
    for (k = N - 1; k >= 0; --k)
        for (j = 0; j < N; ++j) {
            xreal s = b[k * N + j];
            for (i = k + 1; i < N; ++i)
                s -= a[k * N + i] * b[i * N + j];
            b[k * N + j] = s / a[k * N + k];
        }
    return 1;
}

/* 1-norm (largest column sum of |entries|) of the N x N matrix a. */
static double norm1(const xreal *a, int N)
{
    double best = 0.0;
    int i, j;
    for (j = 0; j < N; ++j) {
        double c = 0.0;
        for (i = 0; i < N; ++i)
            c += fabs((double)a[i * N + j]);
        if (c > best)
            best = c;
    }
    return best;
}

/* Extra squarings ell(A, m) of Al-Mohy and Higham (2009): from the exact 1-norm of |A|^(2m+1). */
static int ell(plant_model *m, const xreal *A, int N, int order)
{
    const double u = 1.1102230246251565e-16;   /* 2^-53 */
    double c, nrm = 0.0, alpha, an;
    xreal *v = m->work[6], *w = m->work[7];
    int i, j, k;
    switch (order) {
    case 3: c = 100800.0; break;
    case 5: c = 10059033600.0; break;
    case 7: c = 4487938430976000.0; break;
    case 9: c = 5914384781877411840000.0; break;
    default: c = 113250775606021113483283660800000000.0; break;
    }
    for (j = 0; j < N; ++j)
        v[j] = 1.0;
    for (k = 0; k < 2 * order + 1; ++k) {   /* v <- v |A| */
        for (j = 0; j < N; ++j) {
            xreal s = 0.0;
            for (i = 0; i < N; ++i)
                s += v[i] * fabsl(A[i * N + j]);
            w[j] = s;
        }
        memcpy(v, w, sizeof(xreal) * N);
    }
    for (j = 0; j < N; ++j)
        if ((double)v[j] > nrm)
            nrm = (double)v[j];
    if (nrm == 0.0)
        return 0;
    an = norm1(A, N);
    alpha = nrm / (an * c);
    k = (int)ceil(log2(alpha / u) / (2 * order));
    return k > 0 ? k : 0;
}

/* E = e^M (N x N, in place of M) by scaling and squaring with a diagonal Pade approximant whose
 * order (3, 5, 7, 9, 13) and scaling are chosen from the 1-norms of powers of M as in Al-Mohy and
 * Higham (2009), the algorithm scipy.linalg.expm uses: the same order and scaling give the same
 * result to rounding. */
static int expm(plant_model *m, xreal *M, int N)
{
    static const double b3[] = {120.0, 60.0, 12.0, 1.0};
    static const double b5[] = {30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0};
    static const double b7[] = {17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0};
    static const double b9[] = {17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0, 2162160.0,
                                110880.0, 3960.0, 90.0, 1.0};
    static const double b13[] = {64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
                                 1187353796428800.0, 129060195264000.0, 10559470521600.0, 670442572800.0,
                                 33522128640.0, 1323241920.0, 40840800.0, 960960.0, 16380.0, 182.0, 1.0};
    static const double theta[5] = {1.495585217958292e-2, 2.539398330063230e-1, 9.504178996162932e-1,
                                    2.097847961257068e0, 5.371920351148152e0};
    xreal *A2 = m->work[0], *A4 = m->work[1], *A6 = m->work[2], *A8 = m->work[3], *U = m->work[4],
           *V = m->work[5], *T = m->work[6], *P = m->work[7];
    double d4, d6, d8, d10, eta1, eta3, eta4, eta5;
    int i, j, s = 0, order = 13, NN = N * N;
    const double *b = b13;
    if (!isfinite(norm1(M, N)))
        return 0;
    matmul(M, N, M, N, A2, N, N, N, N);
    matmul(A2, N, A2, N, A4, N, N, N, N);
    matmul(A4, N, A2, N, A6, N, N, N, N);
    d4 = pow(norm1(A4, N), 0.25);
    d6 = pow(norm1(A6, N), 1.0 / 6.0);
    eta1 = d4 > d6 ? d4 : d6;
    if (eta1 <= theta[0] && ell(m, M, N, 3) == 0) {
        order = 3; b = b3;
    } else if (eta1 <= theta[1] && ell(m, M, N, 5) == 0) {
        order = 5; b = b5;
    } else {
        matmul(A6, N, A2, N, A8, N, N, N, N);
        d8 = pow(norm1(A8, N), 0.125);
        eta3 = d6 > d8 ? d6 : d8;
        if (eta3 <= theta[2] && ell(m, M, N, 7) == 0) {
            order = 7; b = b7;
        } else if (eta3 <= theta[3] && ell(m, M, N, 9) == 0) {
            order = 9; b = b9;
        } else {
            matmul(A4, N, A6, N, T, N, N, N, N);
            d10 = pow(norm1(T, N), 0.1);
            eta4 = d8 > d10 ? d8 : d10;
            eta5 = eta3 < eta4 ? eta3 : eta4;
            s = (int)ceil(log2(eta5 / theta[4]));
            if (s < 0)
                s = 0;
            for (i = 0; i < NN; ++i)
                M[i] *= (xreal)ldexp(1.0, -s);
            j = ell(m, M, N, 13);
            if (j) {
                for (i = 0; i < NN; ++i)
                    M[i] *= (xreal)ldexp(1.0, -j);
                s += j;
            }
            for (i = 0; i < NN; ++i) {
                A2[i] *= (xreal)ldexp(1.0, -2 * s);
                A4[i] *= (xreal)ldexp(1.0, -4 * s);
                A6[i] *= (xreal)ldexp(1.0, -6 * s);
            }
        }
    }
    /* odd part U = M (sum b_{2k+1} M^{2k}), even part V = sum b_{2k} M^{2k} */
    if (order == 13) {
        for (i = 0; i < NN; ++i)
            T[i] = b[13] * A6[i] + b[11] * A4[i] + b[9] * A2[i];
        matmul(A6, N, T, N, P, N, N, N, N);
        for (i = 0; i < NN; ++i)
            P[i] += b[7] * A6[i] + b[5] * A4[i] + b[3] * A2[i];
        for (i = 0; i < N; ++i)
            P[i * N + i] += b[1];
        matmul(M, N, P, N, U, N, N, N, N);
        for (i = 0; i < NN; ++i)
            T[i] = b[12] * A6[i] + b[10] * A4[i] + b[8] * A2[i];
        matmul(A6, N, T, N, V, N, N, N, N);
        for (i = 0; i < NN; ++i)
            V[i] += b[6] * A6[i] + b[4] * A4[i] + b[2] * A2[i];
        for (i = 0; i < N; ++i)
            V[i * N + i] += b[0];
    } else {
        const xreal *pw[5];
        int k;
        pw[0] = NULL; pw[1] = A2; pw[2] = A4; pw[3] = A6; pw[4] = A8;
        for (i = 0; i < NN; ++i) {
            xreal odd = 0.0, even = 0.0;
            for (k = (order - 1) / 2; k >= 1; --k) {
                odd += b[2 * k + 1] * pw[k][i];
                even += b[2 * k] * pw[k][i];
            }
            P[i] = odd;
            V[i] = even;
        }
        for (i = 0; i < N; ++i) {
            P[i * N + i] += b[1];
            V[i * N + i] += b[0];
        }
        matmul(M, N, P, N, U, N, N, N, N);
    }
    for (i = 0; i < NN; ++i) {
        P[i] = V[i] - U[i];   /* (V - U) R = (V + U) */
        T[i] = V[i] + U[i];
    }
    if (!lu_solve(P, T, N, m->piv))
        return 0;
    for (i = 0; i < s; ++i) {
        matmul(T, N, T, N, U, N, N, N, N);
        memcpy(T, U, sizeof(xreal) * NN);
    }
    memcpy(M, T, sizeof(xreal) * NN);
    return 1;
}

/* Eigenvalues (wr + i wi) of the n x n matrix a (destroyed): reduction to Hessenberg form by
 * stabilised elementary similarity transformations, then the shifted (Francis double-step)
 * QR iteration.  0 if it does not converge. */
static double sign_of(double a, double b) { return b >= 0.0 ? fabs(a) : -fabs(a); }

static int eigenvalues(double a[NX][NX], int n, double *wr, double *wi)
{
    int nn, m, l, k, j, its, i, mmin;
    double z = 0, y, x, w, v, u, t, s, r = 0, q = 0, p = 0, anorm = 0.0;
    /* Hessenberg */
    for (m = 1; m < n - 1; ++m) {
        x = 0.0;
        i = m;
        for (j = m; j < n; ++j)
            if (fabs(a[j][m - 1]) > fabs(x)) {
                x = a[j][m - 1];
                i = j;
            }
        if (i != m) {
            for (j = m - 1; j < n; ++j) { y = a[i][j]; a[i][j] = a[m][j]; a[m][j] = y; }
            for (j = 0; j < n; ++j) { y = a[j][i]; a[j][i] = a[j][m]; a[j][m] = y; }
        }
        if (x != 0.0)
            for (i = m + 1; i < n; ++i) {
                y = a[i][m - 1];
                if (y != 0.0) {
                    y /= x;
                    a[i][m - 1] = y;
                    for (j = m; j < n; ++j) a[i][j] -= y * a[m][j];
                    for (j = 0; j < n; ++j) a[j][m] += y * a[j][i];
                }
            }
    }
    for (i = 2; i < n; ++i)
        for (j = 0; j < i - 1; ++j)
            a[i][j] = 0.0;
    /* QR */
    for (i = 0; i < n; ++i)
        for (j = i > 0 ? i - 1 : 0; j < n; ++j)
            anorm += fabs(a[i][j]);
    nn = n - 1;
    t = 0.0;
    while (nn >= 0) {
        its = 0;
        do {
            for (l = nn; l >= 1; --l) {
                s = fabs(a[l - 1][l - 1]) + fabs(a[l][l]);
                if (s == 0.0)
                    s = anorm;
                if (fabs(a[l][l - 1]) + s == s) {
                    a[l][l - 1] = 0.0;
                    break;
                }
            }
            x = a[nn][nn];
            if (l == nn) {
                wr[nn] = x + t;
                wi[nn--] = 0.0;
            } else {
                y = a[nn - 1][nn - 1];
                w = a[nn][nn - 1] * a[nn - 1][nn];
                if (l == nn - 1) {
                    p = 0.5 * (y - x);
                    q = p * p + w;
                    z = sqrt(fabs(q));
                    x += t;
                    if (q >= 0.0) {
                        z = p + sign_of(z, p);
                        wr[nn - 1] = wr[nn] = x + z;
                        if (z != 0.0)
                            wr[nn] = x - w / z;
                        wi[nn - 1] = wi[nn] = 0.0;
                    } else {
                        wr[nn - 1] = wr[nn] = x + p;
                        wi[nn - 1] = -(wi[nn] = z);
                    }
                    nn -= 2;
                } else {
                    if (its == 60)
                        return 0;
                    if (its == 10 || its == 20) {   /* exceptional shift */
                        t += x;
                        for (i = 0; i <= nn; ++i)
                            a[i][i] -= x;
                        s = fabs(a[nn][nn - 1]) + fabs(a[nn - 1][nn - 2]);
                        y = x = 0.75 * s;
                        w = -0.4375 * s * s;
                    }
                    ++its;
                    for (m = nn - 2; m >= l; --m) {
                        z = a[m][m];
                        r = x - z;
                        s = y - z;
                        p = (r * s - w) / a[m + 1][m] + a[m][m + 1];
                        q = a[m + 1][m + 1] - z - r - s;
                        r = a[m + 2][m + 1];
                        s = fabs(p) + fabs(q) + fabs(r);
                        p /= s;
                        q /= s;
                        r /= s;
                        if (m == l)
                            break;
                        u = fabs(a[m][m - 1]) * (fabs(q) + fabs(r));
                        v = fabs(p) * (fabs(a[m - 1][m - 1]) + fabs(z) + fabs(a[m + 1][m + 1]));
                        if (u + v == v)
                            break;
                    }
                    for (i = m + 2; i <= nn; ++i) {
                        a[i][i - 2] = 0.0;
                        if (i != m + 2)
                            a[i][i - 3] = 0.0;
                    }
                    for (k = m; k <= nn - 1; ++k) {
                        if (k != m) {
                            p = a[k][k - 1];
                            q = a[k + 1][k - 1];
                            r = 0.0;
                            if (k != nn - 1)
                                r = a[k + 2][k - 1];
                            if ((x = fabs(p) + fabs(q) + fabs(r)) != 0.0) {
                                p /= x;
                                q /= x;
                                r /= x;
                            }
                        }
                        if ((s = sign_of(sqrt(p * p + q * q + r * r), p)) != 0.0) {
                            if (k == m) {
                                if (l != m)
                                    a[k][k - 1] = -a[k][k - 1];
                            } else {
                                a[k][k - 1] = -s * x;
                            }
                            p += s;
                            x = p / s;
                            y = q / s;
                            z = r / s;
                            q /= p;
                            r /= p;
                            for (j = k; j <= nn; ++j) {
                                p = a[k][j] + q * a[k + 1][j];
                                if (k != nn - 1) {
                                    p += r * a[k + 2][j];
                                    a[k + 2][j] -= p * z;
                                }
                                a[k + 1][j] -= p * y;
                                a[k][j] -= p * x;
                            }
                            mmin = nn < k + 3 ? nn : k + 3;
                            for (i = l; i <= mmin; ++i) {
                                p = x * a[i][k] + y * a[i][k + 1];
                                if (k != nn - 1) {
                                    p += z * a[i][k + 2];
                                    a[i][k + 2] -= p * r;
                                }
                                a[i][k + 1] -= p * q;
                                a[i][k] -= p;
                            }
                        }
                    }
                }
            }
        } while (l < nn - 1);
    }
    return 1;
}

/* ------------------------------------------------------------------ random numbers (numpy's streams) */
typedef unsigned long long u64;
typedef unsigned int u32;
typedef struct { u64 hi, lo; } u128;

static u128 add128(u128 a, u128 b)
{
    u128 r;
    r.lo = a.lo + b.lo;
    r.hi = a.hi + b.hi + (r.lo < a.lo);
    return r;
}

static u128 mul128(u128 a, u128 b)
{
    /* low 128 bits of a * b */
    u64 a0 = a.lo & 0xffffffffULL, a1 = a.lo >> 32, b0 = b.lo & 0xffffffffULL, b1 = b.lo >> 32;
    u64 p00 = a0 * b0, p01 = a0 * b1, p10 = a1 * b0, p11 = a1 * b1;
    u64 mid = (p00 >> 32) + (p01 & 0xffffffffULL) + (p10 & 0xffffffffULL);
    u128 r;
    r.lo = (p00 & 0xffffffffULL) | (mid << 32);
    r.hi = p11 + (p01 >> 32) + (p10 >> 32) + (mid >> 32) + a.hi * b.lo + a.lo * b.hi;
    return r;
}

typedef struct { u128 state, inc; } pcg64;

static void pcg_step(pcg64 *g)
{
    static const u128 MULT = {2549297995355413924ULL, 4865540595714422341ULL};
    g->state = add128(mul128(g->state, MULT), g->inc);
}

static u64 pcg_next(pcg64 *g)
{
    u64 x;
    unsigned rot;
    pcg_step(g);
    x = g->state.hi ^ g->state.lo;
    rot = (unsigned)(g->state.hi >> 58);
    return (x >> rot) | (x << ((64 - rot) & 63));
}

static double pcg_double(pcg64 *g) { return (double)(pcg_next(g) >> 11) * (1.0 / 9007199254740992.0); }

/* numpy.random.default_rng(entropy): SeedSequence (pool of 4 words) then PCG64. */
static void rng_seed(pcg64 *g, const long long *entropy, int nent)
{
    enum { POOL = 4 };
    const u32 INIT_A = 0x43b0d7e5u, MULT_A = 0x931e8875u, INIT_B = 0x8b51f9ddu, MULT_B = 0x58f38dedu,
              MIX_L = 0xca01f9ddu, MIX_R = 0x4973f715u;
    u32 words[16], pool[POOL], hc = INIT_A, st[8];
    int nw = 0, i, j;
    u128 s, inc;
    for (i = 0; i < nent && nw < 14; ++i) {   /* each integer as 32-bit words, least significant first */
        u64 v = (u64)entropy[i];
        words[nw++] = (u32)(v & 0xffffffffu);
        if (v >> 32)
            words[nw++] = (u32)(v >> 32);
    }
#define HASHMIX(val) (tmp = (val) ^ hc, hc *= MULT_A, tmp *= hc, tmp ^ (tmp >> 16))
    {
        u32 tmp;
        for (i = 0; i < POOL; ++i)
            pool[i] = HASHMIX(i < nw ? words[i] : 0u);
        for (i = 0; i < POOL; ++i)
            for (j = 0; j < POOL; ++j)
                if (i != j) {
                    u32 h = HASHMIX(pool[i]), r = MIX_L * pool[j] - MIX_R * h;
                    pool[j] = r ^ (r >> 16);
                }
        for (i = POOL; i < nw; ++i)
            for (j = 0; j < POOL; ++j) {
                u32 h = HASHMIX(words[i]), r = MIX_L * pool[j] - MIX_R * h;
                pool[j] = r ^ (r >> 16);
            }
    }
#undef HASHMIX
    hc = INIT_B;
    for (i = 0; i < 8; ++i) {
        u32 d = pool[i % POOL];
        d ^= hc;
        hc *= MULT_B;
        d *= hc;
        d ^= d >> 16;
        st[i] = d;
    }
    s.hi = (u64)st[0] | ((u64)st[1] << 32);
    s.lo = (u64)st[2] | ((u64)st[3] << 32);
    inc.hi = (u64)st[4] | ((u64)st[5] << 32);
    inc.lo = (u64)st[6] | ((u64)st[7] << 32);
    g->state.hi = g->state.lo = 0;
    g->inc.hi = (inc.hi << 1) | (inc.lo >> 63);
    g->inc.lo = (inc.lo << 1) | 1u;
    pcg_step(g);
    g->state = add128(g->state, s);
    pcg_step(g);
}

void plant_rng_raw(const long long *entropy, int nent, unsigned long long *out, int count)
{
    pcg64 g;
    int i;
    rng_seed(&g, entropy, nent);
    for (i = 0; i < count; ++i)
        out[i] = pcg_next(&g);
}

/* Tables of numpy's 256-layer ziggurat for the standard normal (right end r, equal layer area v). */
static const double ZIG_R = 3.6541528853610088;

static void ziggurat_tables(plant_model *m)
{
    const double two52 = 4503599627370496.0, r = ZIG_R;
    const double v = r * exp(-0.5 * r * r) + sqrt(TWO_PI / 4.0) * erfc(r / sqrt(2.0));
    double dn = r, tn = r, q = v / exp(-0.5 * dn * dn);
    int i;
    m->zig_k[0] = (u64)((dn / q) * two52);
    m->zig_k[1] = 0;
    m->zig_w[0] = q / two52;
    m->zig_w[255] = dn / two52;
    m->zig_f[0] = 1.0;
    m->zig_f[255] = exp(-0.5 * dn * dn);
    for (i = 254; i >= 1; --i) {
        dn = sqrt(-2.0 * log(v / dn + exp(-0.5 * dn * dn)));
        m->zig_k[i + 1] = (u64)((dn / tn) * two52);
        tn = dn;
        m->zig_f[i] = exp(-0.5 * dn * dn);
        m->zig_w[i] = dn / two52;
    }
}

static double zig_normal(const plant_model *m, pcg64 *g)
{
    for (;;) {
        u64 r = pcg_next(g), rabs;
        int idx = (int)(r & 0xff), sign;
        double x;
        r >>= 8;
        sign = (int)(r & 1u);
        rabs = (r >> 1) & 0x000fffffffffffffULL;
        x = (double)rabs * m->zig_w[idx];
        if (sign)
            x = -x;
        if (rabs < m->zig_k[idx])
            return x;
        if (idx == 0) {
            for (;;) {
                double xx = -(1.0 / ZIG_R) * log1p(-pcg_double(g));
                double yy = -log1p(-pcg_double(g));
                if (yy + yy > xx * xx)
                    return ((rabs >> 8) & 1u) ? -(ZIG_R + xx) : ZIG_R + xx;
            }
        } else if ((m->zig_f[idx - 1] - m->zig_f[idx]) * pcg_double(g) + m->zig_f[idx] < exp(-0.5 * x * x)) {
            return x;
        }
    }
}

void plant_rng_normal(const plant_model *m, const long long *entropy, int nent, double *out, int count)
{
    pcg64 g;
    int i;
    rng_seed(&g, entropy, nent);
    for (i = 0; i < count; ++i)
        out[i] = zig_normal(m, &g);
}

/* ------------------------------------------------------------------ set-up */
static void state_bound(plant_model *m)
{
    const double ANGLE_BOUND = 1.0e4, RATE_FACTOR = 100.0, BIG = 1.79769313486231570815e308;
    int n = m->n, j;
    for (j = 0; j < n; ++j) {
        double volts = m->p.u_max[j] + 4.0 * fabs(m->p.dist_amplitude);
        double speed = RATE_FACTOR * volts / m->p.Kb[j];
        double b[5];
        b[0] = ANGLE_BOUND;
        b[1] = m->p.r[j] * speed;
        b[2] = ANGLE_BOUND / m->p.r[j];
        b[3] = speed;
        b[4] = RATE_FACTOR * volts / m->p.Ra[j];
        for (int k = 0; k < 5; ++k)
            m->state_bound[k * n + j] = isfinite(b[k]) ? b[k] : BIG;
    }
}

int plant_init(plant_model *m, const plant_params *p, char *msg, size_t len)
{
    int rc = plant_check(p, msg, len), n, i, j, ne, ns = 0;
    const double eps = 1e-6;
    double a[NX][NX], wr[NX], wi[NX], mod[NX], y[3 * NM], fp[NM], fm[NM], el_min, omax = 0.0;
    if (rc != PLANT_OK)
        return rc;
    memset(m, 0, sizeof *m);
    m->p = *p;
    m->n = n = p->n;
    m->nx = 5 * n;
    if (p->kind == PLANT_SINGLE_LINK) {
        m->D0 = p->I + p->m * (p->lc * p->lc);
        m->mgl = p->m * p->g0 * p->lc;
        m->mgl_D = m->mgl / m->D0;
    } else if (p->kind == PLANT_URDF) {
        chain_state cs;
        double D[NM * NM];
        for (i = 0; i < n; ++i)
            chain_shape(m, i);
        memset(y, 0, sizeof y);
        chain_kinematics(m, y, &cs);
        m->U0 = chain_potential(&cs, p->g0);
        chain_D(&cs, D);
        if (!positive_definite(D, n))
            return fail(msg, len, "rigid", D[0], "the link inertia matrix D(theta) at theta = 0 (this is D_11) must "
                        "be finite and positive definite");
    } else {
        m->a2 = p->I1 + p->I2 + p->m1 * (p->lc1 * p->lc1) + p->m2 * (p->l1 * p->l1 + p->lc2 * p->lc2);
        m->b2 = p->m2 * p->l1 * p->lc2;
        m->d2 = p->I2 + p->m2 * (p->lc2 * p->lc2);
        m->g1 = p->g0 * (p->m1 * p->lc1 + p->m2 * p->l1);
        m->g2 = p->g0 * p->m2 * p->lc2;
    }
    /* A: eqs. (2)-(3) exactly, the link rows by central differences at rest (as fjedr does) */
    for (j = 0; j < n; ++j) {
        m->A[j][n + j] = 1.0;
        m->A[2 * n + j][3 * n + j] = 1.0;
    }
    for (j = 0; j < 3 * n; ++j) {
        memset(y, 0, sizeof y);
        y[j] = eps;
        accel_for_jacobian(m, y, fp);
        y[j] = -eps;
        accel_for_jacobian(m, y, fm);
        for (i = 0; i < n; ++i)
            m->A[n + i][j] = (fp[i] - fm[i]) / (2 * eps);
    }
    for (j = 0; j < n; ++j) {
        m->A[3 * n + j][j] = p->r[j] * p->K[j] / p->J[j];
        m->A[3 * n + j][2 * n + j] = -(p->r[j] * p->r[j]) * p->K[j] / p->J[j];
        m->A[3 * n + j][3 * n + j] = -p->B[j] / p->J[j];
        m->A[3 * n + j][4 * n + j] = p->Km[j] / p->J[j];
        m->A[4 * n + j][3 * n + j] = -p->Kb[j] / p->La[j];
        m->A[4 * n + j][4 * n + j] = -p->Ra[j] / p->La[j];
    }
    for (i = 0; i < m->nx; ++i)
        for (j = 0; j < m->nx; ++j)
            if (!isfinite(m->A[i][j]))
                return fail(msg, len, "rigid, joint", m->A[i][j], "the dynamics linearised at rest have non-finite "
                            "coefficients: the values are not a physical plant");
    /* substep from the eigenvalues: the n fastest are the electrical poles */
    memcpy(a, m->A, sizeof a);
    if (!eigenvalues(a, m->nx, wr, wi))
        return fail(msg, len, "rigid, joint", 0.0, "the eigenvalues of the linear part did not converge");
    ne = m->nx;
    for (i = 0; i < ne; ++i)
        mod[i] = hypot(wr[i], wi[i]);
    for (i = 1; i < ne; ++i)   /* sort ascending */
        for (j = i; j > 0 && mod[j - 1] > mod[j]; --j) {
            double t = mod[j]; mod[j] = mod[j - 1]; mod[j - 1] = t;
        }
    el_min = mod[ne - n];
    for (i = 0; i < ne; ++i)
        if (mod[i] < el_min * (1 - 1e-9) && mod[i] > omax)
            omax = mod[i];
    m->omega_max = omax > 0.0 ? omax : 1.0;
    m->h_max = p->substep_per_period * TWO_PI / m->omega_max;
    /* S: what N needs of a stage value */
    if (p->kind == PLANT_SINGLE_LINK) {
        m->S[0][0] = 1.0;
        ns = 1;
    } else {
        for (j = 0; j < 2 * n; ++j)
            m->S[j][j] = 1.0;
        for (j = 0; j < n; ++j) {
            m->S[2 * n + j][j] = -p->K[j];
            m->S[2 * n + j][2 * n + j] = p->K[j] * p->r[j];
        }
        for (j = 0; j < n; ++j)
            for (i = 0; i < m->nx; ++i)
                m->S[3 * n + j][i] = m->A[n + j][i];
        ns = 4 * n;
    }
    m->ns = ns;
    /* disturbance noise terms: default_rng(seed).uniform(0, f, (n, 64)), then .uniform(0, 2 pi, (n, 64)) */
    if (p->dist_kind == PLANT_DIST_NOISE) {
        pcg64 g;
        long long seed = p->dist_seed;
        rng_seed(&g, &seed, 1);
        for (i = 0; i < n; ++i)
            for (j = 0; j < PLANT_NOISE_TERMS; ++j)
                m->dist_w[i][j] = TWO_PI * (0.0 + p->dist_frequency * pcg_double(&g));
        for (i = 0; i < n; ++i)
            for (j = 0; j < PLANT_NOISE_TERMS; ++j)
                m->dist_phase[i][j] = 0.0 + TWO_PI * pcg_double(&g);
        m->dist_amp = p->dist_amplitude * sqrt(2.0 / PLANT_NOISE_TERMS);
    }
    ziggurat_tables(m);
    state_bound(m);
    m->plan_dt = -1.0;
    return PLANT_OK;
}

/* ------------------------------------------------------------------ plan of an interval */
int plant_substeps(const plant_model *m, double dt)
{
    double k;
    if (!isfinite(dt))
        return 0;
    k = ceil(dt / m->h_max - 1e-9);
    if (k < 1)
        k = 1;
    if (!(k <= PLANT_MAX_SUBSTEPS))
        return 0;
    return (int)k;
}

/* e^{hA}, phi_1, phi_2, phi_3 of hA (each nx x nx, row-major with leading dimension nx). */
static int phi_functions(plant_model *m, double h, double *E, double *p1, double *p2, double *p3)
{
    int nx = m->nx, N = 4 * nx, i, j;
    xreal *Mbuf = m->aug;
    memset(Mbuf, 0, sizeof(xreal) * N * N);
    for (i = 0; i < nx; ++i) {
        for (j = 0; j < nx; ++j)
            Mbuf[i * N + j] = (xreal)(h * m->A[i][j]);
        Mbuf[i * N + nx + i] = 1.0;
        Mbuf[(nx + i) * N + 2 * nx + i] = 1.0;
        Mbuf[(2 * nx + i) * N + 3 * nx + i] = 1.0;
    }
    if (!expm(m, Mbuf, N))
        return 0;
    for (i = 0; i < nx; ++i)
        for (j = 0; j < nx; ++j) {
            E[i * nx + j] = (double)Mbuf[i * N + j];
            p1[i * nx + j] = (double)Mbuf[i * N + nx + j];
            p2[i * nx + j] = (double)Mbuf[i * N + 2 * nx + j];
            p3[i * nx + j] = (double)Mbuf[i * N + 3 * nx + j];
        }
    return 1;
}

/* The stage matrices and the update of an interval dt (fjedr.integrate.Integrator._plan). */
static int plant_plan(plant_model *m, double dt)
{
    int n = m->n, nx = m->nx, ns = m->ns, k, i, j, c, s;
    double h, E[NX * NX], p1[NX * NX], p2[NX * NX], p3[NX * NX], E2[NX * NX], q1[NX * NX], tmp[NX * NX];
    double Q[NX * NX], F1[NX * NX], F2[NX * NX], F3[NX * NX];
    double Y[3][NX][9 * NM];   /* Y_a, Y_b, Y_c */
    const int width[4] = {5 * n, 7 * n, 8 * n, 9 * n};
    if (dt == m->plan_dt)
        return PLANT_OK;
    k = plant_substeps(m, dt);
    if (k == 0)
        return PLANT_E_LIMIT;
    h = dt / k;
    if (!phi_functions(m, h, E, p1, p2, p3) || !phi_functions(m, 0.5 * h, E2, q1, tmp, tmp))
        return PLANT_E_LIMIT;
    for (i = 0; i < nx * nx; ++i) {
        Q[i] = 0.5 * h * q1[i];
        F1[i] = h * (p1[i] - 3 * p2[i] + 4 * p3[i]);
        F2[i] = 2 * h * (p2[i] - 2 * p3[i]);
        F3[i] = h * (4 * p3[i] - p2[i]);
    }
    memset(Y, 0, sizeof Y);
    for (i = 0; i < nx; ++i) {
        for (j = 0; j < nx; ++j) {
            double e2e2 = 0.0;
            for (c = 0; c < nx; ++c)
                e2e2 += E2[i * nx + c] * E2[c * nx + j];
            Y[0][i][j] = Y[1][i][j] = E2[i * nx + j];
            Y[2][i][j] = e2e2;
        }
        for (j = 0; j < n; ++j) {
            double qb = Q[i * nx + 4 * n + j], qn = Q[i * nx + n + j], e2qb = 0.0, e2qn = 0.0;
            for (c = 0; c < nx; ++c) {
                e2qb += E2[i * nx + c] * Q[c * nx + 4 * n + j];
                e2qn += E2[i * nx + c] * Q[c * nx + n + j];
            }
            Y[0][i][5 * n + j] = qb;
            Y[0][i][6 * n + j] = qn;
            Y[1][i][5 * n + j] = qb;
            Y[1][i][7 * n + j] = qn;
            Y[2][i][5 * n + j] = e2qb + qb;
            Y[2][i][6 * n + j] = e2qn - qn;
            Y[2][i][8 * n + j] = 2 * qn;
            m->Y_new[5 * n + j][i] = h * p1[i * nx + 4 * n + j];
            m->Y_new[6 * n + j][i] = F1[i * nx + n + j];
            m->Y_new[7 * n + j][i] = F2[i * nx + n + j];
            m->Y_new[8 * n + j][i] = F2[i * nx + n + j];
            m->Y_new[9 * n + j][i] = F3[i * nx + n + j];
        }
        for (j = 0; j < nx; ++j)
            m->Y_new[j][i] = E[i * nx + j];
    }
    memset(m->Y_err, 0, sizeof m->Y_err);
    for (i = 0; i < n; ++i)
        for (j = 0; j < n; ++j) {
            m->Y_err[6 * n + j][i] = F1[i * nx + n + j] - h * p1[i * nx + n + j] + h * p2[i * nx + n + j];
            m->Y_err[7 * n + j][i] = m->Y_err[8 * n + j][i] = F2[i * nx + n + j];
            m->Y_err[9 * n + j][i] = F3[i * nx + n + j] - h * p2[i * nx + n + j];
        }
    /* stages: S, S Y_a, S Y_b, S Y_c */
    for (s = 0; s < 4; ++s)
        for (i = 0; i < ns; ++i)
            for (j = 0; j < width[s]; ++j) {
                double acc = 0.0;
                if (s == 0) {
                    acc = m->S[i][j];
                } else {
                    for (c = 0; c < nx; ++c)
                        acc += m->S[i][c] * Y[s - 1][c][j];
                }
                m->G[s][j][i] = acc;
            }
    m->plan_dt = dt;
    m->plan_m = k;
    return PLANT_OK;
}

/* N of a stage from S y (into out, n entries). */
static void residual(const plant_model *m, const double *Sy, double *out)
{
    int n = m->n, i;
    if (m->p.kind == PLANT_SINGLE_LINK) {
        out[0] = m->mgl_D * (Sy[0] - sin(Sy[0]));
    } else {
        link_acceleration(m, Sy, Sy + n, Sy + 2 * n, out);
        for (i = 0; i < n; ++i)
            out[i] = out[i] - Sy[3 * n + i];
    }
}

/* out (w = 4 or 8 rows) = the rows of M from M[0] (stored column by column, ld apart) times z; each row summed
 * over j = 0, 1, ... from 0, as a row-major loop does: w independent sums the processor overlaps. */
SMALL void matvec_rows(const double *M, int ld, int cols, const double *z, double *out, const int w)
{
    double a[8] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    int j, r;
    for (j = 0; j < cols; ++j, M += ld) {
        const double zj = z[j];
        for (r = 0; r < w; ++r)
            a[r] += M[r] * zj;
    }
    for (r = 0; r < w; ++r)
        out[r] = a[r];
}

/* out = M z for the rows x cols matrix M stored column by column (row i of column j at M[j * ld + i]), rows
 * padded to a multiple of 4 (so are out and ld), eight rows at a time, then four. */
static void matvec_cols(const double *M, int ld, int rows, int cols, const double *z, double *out)
{
    int i;
    for (i = 0; i + 8 <= rows; i += 8)
        matvec_rows(M + i, ld, cols, z, out + i, 8);
    for (; i < rows; i += 4)
        matvec_rows(M + i, ld, cols, z, out + i, 4);
}

int plant_step(plant_model *m, double *x, double dt, const double *u, const double *phi)
{
    int n = m->n, nx = m->nx, ns = m->ns, i, k, s, rc;
    const int width[4] = {5 * n, 7 * n, 8 * n, 9 * n};
    double z[10 * NM], Sy[PLANT_PAD4(4 * NM)], xn[PLANT_PAD4(NX)], err[NM], e_k[PLANT_PAD4(NM)], e = 0.0;
    if (!isfinite(dt))
        return PLANT_E_INPUT;
    for (i = 0; i < n; ++i)
        if (!isfinite(u[i]) || (phi && !isfinite(phi[i])))
            return PLANT_E_INPUT;
    if (dt <= 0)
        return PLANT_OK;
    rc = plant_plan(m, dt);
    if (rc != PLANT_OK)
        return rc;
    for (i = 0; i < n; ++i) {
        double v = u[i] > -m->p.u_max[i] ? u[i] : -m->p.u_max[i];   /* sat, eq. (4) */
        v = v < m->p.u_max[i] ? v : m->p.u_max[i];
        v = v - (phi ? phi[i] : 0.0);
        z[5 * n + i] = v / m->p.La[i];
        err[i] = 0.0;
    }
    memcpy(xn, x, sizeof(double) * nx);
    for (k = 0; k < m->plan_m; ++k) {
        memcpy(z, xn, sizeof(double) * nx);
        for (s = 0; s < 4; ++s) {
            matvec_cols(m->G[s][0], PLANT_PAD4(4 * NM), ns, width[s], z, Sy);
            residual(m, Sy, z + (6 + s) * n);
        }
        matvec_cols(m->Y_new[0], PLANT_PAD4(NX), nx, 10 * n, z, xn);
        matvec_cols(m->Y_err[6 * n], PLANT_PAD4(NM), n, 4 * n, z + 6 * n, e_k);
        for (i = 0; i < n; ++i)
            err[i] += e_k[i];
    }
    for (i = 0; i < nx; ++i)
        if (!isfinite(xn[i]))
            return PLANT_E_STATE;
    for (i = 0; i < n; ++i)
        if (fabs(err[i]) > e)
            e = fabs(err[i]);
    m->last_error = e;
    if (e > m->error_estimate_max)
        m->error_estimate_max = e;
    if (e > PLANT_ERROR_TOLERANCE)
        m->intervals_over_tolerance++;
    memcpy(x, xn, sizeof(double) * nx);
    return PLANT_OK;
}

/* ------------------------------------------------------------------ disturbance, sensors, energy */
/* numpy's pairwise sum of 64 terms (8 interleaved partial sums, then a fixed tree). */
static double sum64(const double *v)
{
    double r[8];
    int i, j;
    for (j = 0; j < 8; ++j)
        r[j] = v[j];
    for (i = 8; i < PLANT_NOISE_TERMS; i += 8)
        for (j = 0; j < 8; ++j)
            r[j] += v[i + j];
    return ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
}

void plant_disturbance(const plant_model *m, double t, double *phi)
{
    const plant_params *p = &m->p;
    double a = p->dist_amplitude, v = 0.0;
    int i, j;
    if (p->dist_kind == PLANT_DIST_NOISE && a != 0.0) {
        double terms[PLANT_NOISE_TERMS];
        for (i = 0; i < m->n; ++i) {
            for (j = 0; j < PLANT_NOISE_TERMS; ++j)
                terms[j] = sin(m->dist_w[i][j] * t + m->dist_phase[i][j]);
            phi[i] = m->dist_amp * sum64(terms);
        }
        return;
    }
    if (a != 0.0) {
        if (p->dist_kind == PLANT_DIST_CONSTANT)
            v = a;
        else if (p->dist_kind == PLANT_DIST_SINUSOID)
            v = a * sin(TWO_PI * p->dist_frequency * t);
        else if (p->dist_kind == PLANT_DIST_STEP)
            v = t >= p->dist_t0 ? a : 0.0;
    }
    for (i = 0; i < m->n; ++i)
        phi[i] = v;
}

void plant_measure(const plant_model *m, const double *x, long long k, double *theta, double *theta_m)
{
    const plant_params *p = &m->p;
    int n = m->n, i;
    for (i = 0; i < n; ++i) {
        theta[i] = x[i];
        theta_m[i] = x[2 * n + i];
    }
    if (p->noise_std > 0.0) {
        double w[2 * NM];
        long long ent[2];
        ent[0] = p->meas_seed;
        ent[1] = k;
        plant_rng_normal(m, ent, 2, w, 2 * n);
        for (i = 0; i < n; ++i) {
            theta[i] = theta[i] + w[i] * p->noise_std;
            theta_m[i] = theta_m[i] + w[n + i] * p->noise_std;
        }
    }
    if (p->quantum > 0.0)
        for (i = 0; i < n; ++i)
            theta[i] = nearbyint(theta[i] / p->quantum) * p->quantum;   /* round half to even, as np.round */
    if (p->quantum_m > 0.0)
        for (i = 0; i < n; ++i)
            theta_m[i] = nearbyint(theta_m[i] / p->quantum_m) * p->quantum_m;
}

void plant_spring_torque(const plant_model *m, const double *x, double *tau_s)
{
    int n = m->n, i;
    for (i = 0; i < n; ++i)
        tau_s[i] = m->p.K[i] * (m->p.r[i] * x[2 * n + i] - x[i]);
}

double plant_energy(const plant_model *m, const double *x)
{
    const plant_params *p = &m->p;
    int n = m->n, i;
    const double *th = x, *dth = x + n, *thm = x + 2 * n, *dthm = x + 3 * n, *ia = x + 4 * n;
    double kin, pot, sj = 0.0, sk = 0.0, sl = 0.0;
    if (p->kind == PLANT_SINGLE_LINK) {
        kin = dth[0] * m->D0 * dth[0];
        pot = m->mgl * (1.0 - cos(th[0]));
    } else if (p->kind == PLANT_URDF) {
        chain_state cs;
        double D[NM * NM];
        int j;
        chain_kinematics(m, th, &cs);
        chain_D(&cs, D);
        kin = 0.0;
        for (j = 0; j < n; ++j) {   /* (dtheta^T D) dtheta */
            double v = 0.0;
            for (i = 0; i < n; ++i)
                v += dth[i] * D[i * n + j];
            kin += v * dth[j];
        }
        pot = chain_potential(&cs, p->g0) - m->U0;
    } else {
        double c2 = m->b2 * cos(th[1]);
        double D00 = m->a2 + 2 * c2, D01 = m->d2 + c2, D11 = m->d2;
        double v0 = dth[0] * D00 + dth[1] * D01, v1 = dth[0] * D01 + dth[1] * D11;
        kin = v0 * dth[0] + v1 * dth[1];
        pot = m->g1 * (1 - cos(th[0])) + m->g2 * (1 - cos(th[0] + th[1]));
    }
    for (i = 0; i < n; ++i) {
        double tw = p->r[i] * thm[i] - th[i];
        sj += p->J[i] * (dthm[i] * dthm[i]);
        sk += p->K[i] * (tw * tw);
        sl += p->La[i] * (ia[i] * ia[i]);
    }
    return 0.5 * kin + 0.5 * sj + 0.5 * sk + pot + 0.5 * sl;
}

int plant_check_state(const plant_model *m, const double *x)
{
    int i;
    for (i = 0; i < m->nx; ++i)
        if (!(fabs(x[i]) <= m->state_bound[i]))
            return i;
    return -1;
}

void plant_info(const plant_model *m, double *A, double *omega_max, double *h_max, double *error_estimate_max,
                long long *intervals_over_tolerance)
{
    int i, j;
    if (A)
        for (i = 0; i < m->nx; ++i)
            for (j = 0; j < m->nx; ++j)
                A[i * m->nx + j] = m->A[i][j];
    if (omega_max) *omega_max = m->omega_max;
    if (h_max) *h_max = m->h_max;
    if (error_estimate_max) *error_estimate_max = m->error_estimate_max;
    if (intervals_over_tolerance) *intervals_over_tolerance = m->intervals_over_tolerance;
}

int plant_set_plan(plant_model *m, double dt, int substeps, const double *G, const double *Y_new,
                   const double *Y_err)
{
    int n = m->n, nx = m->nx, ns = m->ns, s, i, j, off = 0;
    const int width[4] = {5 * n, 7 * n, 8 * n, 9 * n};
    if (!(isfinite(dt) && dt > 0) || substeps < 1 || substeps > PLANT_MAX_SUBSTEPS)
        return PLANT_E_INPUT;
    for (s = 0; s < 4; ++s)
        for (i = 0; i < ns; ++i)
            for (j = 0; j < width[s]; ++j)
                m->G[s][j][i] = G[off++];
    for (i = 0; i < nx; ++i)
        for (j = 0; j < 10 * n; ++j)
            m->Y_new[j][i] = Y_new[i * 10 * n + j];
    for (i = 0; i < n; ++i)
        for (j = 0; j < 10 * n; ++j)
            m->Y_err[j][i] = Y_err[i * 10 * n + j];
    m->plan_dt = dt;
    m->plan_m = substeps;
    return PLANT_OK;
}

void plant_inertia_rows(const plant_model *m, const double *X, long long rows, double *D)
{
    const int n = m->n;
    long long k;
    for (k = 0; k < rows; ++k) {
        double *d = D + k * n * n;
        if (m->p.kind == PLANT_SINGLE_LINK) {
            d[0] = m->D0;
        } else if (m->p.kind == PLANT_URDF) {
            chain_state cs;
            chain_kinematics(m, X + k * 5 * n, &cs);
            chain_D(&cs, d);
        } else {
            double c2 = m->b2 * cos(X[k * 5 * n + 1]);
            d[0] = m->a2 + 2 * c2;
            d[1] = d[2] = m->d2 + c2;
            d[3] = m->d2;
        }
    }
}

void plant_rigid_terms(const plant_model *m, const double *theta, const double *dtheta, double *D, double *C,
                       double *g)
{
    const plant_params *p = &m->p;
    if (p->kind == PLANT_URDF) {
        chain_state cs;
        chain_kinematics(m, theta, &cs);
        if (D) chain_D(&cs, D);
        if (C) chain_C(&cs, dtheta, C);
        if (g) chain_g(&cs, p->g0, g);
        return;
    }
    if (p->kind == PLANT_SINGLE_LINK) {
        if (D) D[0] = m->D0;
        if (C) C[0] = 0.0;
        if (g) g[0] = m->mgl * sin(theta[0]);
        return;
    }
    {
        double c2 = m->b2 * cos(theta[1]), h = m->b2 * sin(theta[1]), s12 = sin(theta[0] + theta[1]);
        if (D) {
            D[0] = m->a2 + 2 * c2;
            D[1] = D[2] = m->d2 + c2;
            D[3] = m->d2;
        }
        if (C) {
            C[0] = h * -dtheta[1];
            C[1] = h * -(dtheta[0] + dtheta[1]);
            C[2] = h * dtheta[0];
            C[3] = h * 0.0;
        }
        if (g) {
            g[0] = m->g1 * sin(theta[0]) + m->g2 * s12;
            g[1] = m->g2 * s12;
        }
    }
}
