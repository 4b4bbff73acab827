/* rigid — level 1 rigid-body fit and the Section 2.4 q_correct procedure. */
#include "core/rigid.h"

#include "core/simplex.h"
#include "core/tcmath.h"

#include <string.h>

static void centroid(int n, const tc_vec3 *p, tc_vec3 *out)
{
    tc_vec3 c = {0, 0, 0};
    for (int i = 0; i < n; i++)
        c = tc_v3_add(c, p[i]);
    *out = tc_v3_scale(c, 1.0 / n);
}

static void euler_to_mat(const double e[3], double R[9])
{
    /* R = Rz(e2) Ry(e1) Rx(e0) */
    double ca = cos(e[0]), sa = sin(e[0]), cb = cos(e[1]), sb = sin(e[1]), cg = cos(e[2]), sg = sin(e[2]);
    double r[9] = {cg * cb, cg * sb * sa - sg * ca, cg * sb * ca + sg * sa,
                   sg * cb, sg * sb * sa + cg * ca, sg * sb * ca - cg * sa,
                   -sb,     cb * sa,                cb * ca};
    memcpy(R, r, sizeof r);
}

typedef struct {
    int n;
    const tc_vec3 *t, *c;
    tc_vec3 tc, cc;
} fit_ctx;

static double fit_cost(const double *e, void *vctx)
{
    const fit_ctx *f = vctx;
    double R[9], s = 0;
    euler_to_mat(e, R);
    for (int i = 0; i < f->n; i++) {
        tc_vec3 d = tc_v3_sub(tc_v3_sub(f->c[i], f->cc), tc_m3_apply(R, tc_v3_sub(f->t[i], f->tc)));
        s += tc_v3_dot(d, d);
    }
    return s;
}

static int fit_simplex(const fit_ctx *f, double R[9])
{
    /* The paper's method: downhill simplex over Euler angles. Euler space has local minima
     * far from the optimum, so restart from the best point and from a few spread starts. */
    static const double starts[][3] = {{0, 0, 0}, {M_PI, 0, 0}, {0, M_PI, 0}, {0, 0, M_PI},
                                       {M_PI / 2, 0, 0}, {0, M_PI / 2, 0}, {0, 0, M_PI / 2}, {0, 0, -M_PI / 2}};
    double best[3] = {0, 0, 0}, bestf = INFINITY;
    for (size_t s = 0; s < sizeof starts / sizeof starts[0]; s++) {
        double x[3] = {starts[s][0], starts[s][1], starts[s][2]};
        double step[3] = {0.4, 0.4, 0.4};
        for (int round = 0; round < 6; round++) {
            int steps;
            double fmin;
            tc_simplex_minimize(3, fit_cost, (void *)f, x, step, NULL, NULL, 4000, 1e-18, 1e-13, &steps, &fmin);
            step[0] = step[1] = step[2] = 0.05;
            if (fmin < bestf) {
                bestf = fmin;
                memcpy(best, x, sizeof best);
            }
        }
    }
    euler_to_mat(best, R);
    return 0;
}

int tc_rigid_fit(int n, const tc_vec3 *tracked, const tc_vec3 *correct, int method, tc_rigid *rb)
{
    if (n < 3 || !tracked || !correct || !rb)
        return TC_ERR_ARG;
    fit_ctx f = {n, tracked, correct, {0, 0, 0}, {0, 0, 0}};
    centroid(n, tracked, &f.tc);
    centroid(n, correct, &f.cc);
    double H[9] = {0};
    for (int i = 0; i < n; i++) {
        tc_vec3 a = tc_v3_sub(tracked[i], f.tc), b = tc_v3_sub(correct[i], f.cc);
        if (!tc_v3_finite(a) || !tc_v3_finite(b))
            return TC_ERR_GRID;
        double av[3] = {a.x, a.y, a.z}, bv[3] = {b.x, b.y, b.z};
        for (int r = 0; r < 3; r++)
            for (int c = 0; c < 3; c++)
                H[3 * r + c] += av[r] * bv[c];
    }
    double U[9], S[3], Vt[9];
    if (tc_svd3(H, U, S, Vt) != 0)
        return TC_ERR_NUMERIC;
    /* Need rank >= 2 (non-collinear points) for a unique rotation. */
    if (!(S[1] > 1e-12 * S[0]))
        return TC_ERR_GRID;
    if (method == TC_RIGID_SIMPLEX) {
        fit_simplex(&f, rb->R);
    } else {
        /* Kabsch: R = V diag(1,1,d) U^T with d = sign det(V U^T). */
        double V[9], Ut[9], R[9];
        tc_m3_transpose(Vt, V);
        tc_m3_transpose(U, Ut);
        tc_m3_mul(V, Ut, R);
        if (tc_m3_det(R) < 0) {
            for (int r = 0; r < 3; r++)
                V[3 * r + 2] = -V[3 * r + 2];
            tc_m3_mul(V, Ut, R);
        }
        memcpy(rb->R, R, sizeof R);
    }
    rb->t = tc_v3_sub(f.cc, tc_m3_apply(rb->R, f.tc));
    rb->q = tc_q_from_mat(rb->R);
    /* Use the matrix rebuilt from the quaternion so that p and q transforms agree exactly. */
    tc_q_to_mat(rb->q, rb->R);
    rb->t = tc_v3_sub(f.cc, tc_m3_apply(rb->R, f.tc));
    return TC_OK;
}

tc_vec3 tc_rigid_apply_p(const tc_rigid *rb, tc_vec3 p) { return tc_v3_add(tc_m3_apply(rb->R, p), rb->t); }

tc_quat tc_rigid_apply_q(const tc_rigid *rb, tc_quat q) { return tc_q_normalize(tc_q_mul(rb->q, q)); }

void tc_rigid_residuals(const tc_rigid *rb, int n, const tc_vec3 *tracked, const tc_vec3 *correct,
                        double *rms, double *mx)
{
    double s = 0, m = 0;
    for (int i = 0; i < n; i++) {
        double d = tc_v3_norm(tc_v3_sub(correct[i], tc_rigid_apply_p(rb, tracked[i])));
        s += d * d;
        if (d > m)
            m = d;
    }
    *rms = n > 0 ? sqrt(s / n) : 0;
    *mx = m;
}

/* Frame {G}: X = a, Y = a x b, Z = a x (a x b), as a quaternion. */
static int frame_quat(tc_vec3 a, tc_vec3 b, tc_quat *out)
{
    tc_vec3 y = tc_v3_cross(a, b);
    tc_vec3 z = tc_v3_cross(a, y);
    double na = tc_v3_norm(a), ny = tc_v3_norm(y), nz = tc_v3_norm(z);
    if (!(na > 0) || !(ny > 1e-9 * na * tc_v3_norm(b)) || !(nz > 0))
        return TC_ERR_ARG; /* a and b parallel */
    a = tc_v3_scale(a, 1 / na);
    y = tc_v3_scale(y, 1 / ny);
    z = tc_v3_scale(z, 1 / nz);
    double R[9] = {a.x, y.x, z.x, a.y, y.y, z.y, a.z, y.z, z.z};
    *out = tc_q_from_mat(R);
    return TC_OK;
}

int tc_qcorrect(tc_vec3 a, tc_vec3 b, tc_quat q0, tc_quat q1, tc_quat q2, tc_quat *out)
{
    tc_quat q, qp;
    if (frame_quat(a, b, &q) != TC_OK)
        return TC_ERR_ARG;
    tc_vec3 ap, bp;
    double angle_a, angle_b;
    tc_q_to_axis_angle(tc_q_mul(q1, tc_q_conj(q0)), &ap, &angle_a);
    tc_q_to_axis_angle(tc_q_mul(q2, tc_q_conj(q0)), &bp, &angle_b);
    /* A rotation too small to show an axis cannot identify the frame. */
    if (!(angle_a > 1e-3) || !(angle_b > 1e-3))
        return TC_ERR_ARG;
    if (frame_quat(ap, bp, &qp) != TC_OK)
        return TC_ERR_ARG;
    *out = tc_q_normalize(tc_q_mul(tc_q_mul(q, tc_q_conj(qp)), q0));
    return TC_OK;
}
