/* rbf — multiquadric and r^3 interpolation with a linear polynomial term. */
#include "core/rbf.h"

#include "core/tcmath.h"

#include <lapacke.h>
#include <stdlib.h>
#include <string.h>

static inline double kernel(int k, double r, double c)
{
    return k == TC_RBF_MQ ? sqrt(r * r + c * c) : r * r * r;
}

static tc_vec3 mean_of(int n, const tc_vec3 *p)
{
    tc_vec3 s = {0, 0, 0};
    for (int i = 0; i < n; i++)
        s = tc_v3_add(s, p[i]);
    return tc_v3_scale(s, 1.0 / n);
}

static int args_ok(int kernel_id, int n, const tc_vec3 *ctr, double shape, double h)
{
    return ctr && n >= 4 && n <= 100000 && (kernel_id == TC_RBF_MQ || kernel_id == TC_RBF_TPS) &&
           isfinite(h) && h > 0 && isfinite(shape) && (kernel_id == TC_RBF_TPS || shape > 0);
}

/* Solve the (n+4) x (n+4) saddle-point system for ncomp right-hand sides; w gets (n+4)*ncomp. */
static int solve_weights(int kern, int n, const tc_vec3 *ctr, const int *use, const double *vals, int ncomp,
                         double shape, double h, tc_vec3 m, double *w)
{
    int nn = n + 4;
    double *A = malloc((size_t)nn * nn * sizeof *A);
    lapack_int *piv = malloc((size_t)nn * sizeof *piv);
    if (!A || !piv) {
        free(A);
        free(piv);
        return TC_ERR_NOMEM;
    }
    for (int i = 0; i < n; i++) {
        const tc_vec3 xi = ctr[use ? use[i] : i];
        for (int j = 0; j < n; j++)
            A[(size_t)i * nn + j] = kernel(kern, tc_v3_norm(tc_v3_sub(xi, ctr[use ? use[j] : j])) / h, shape);
        tc_vec3 d = tc_v3_scale(tc_v3_sub(xi, m), 1.0 / h);
        double pr[4] = {1, d.x, d.y, d.z};
        for (int a = 0; a < 4; a++) {
            A[(size_t)i * nn + n + a] = pr[a];
            A[(size_t)(n + a) * nn + i] = pr[a];
        }
        for (int c = 0; c < ncomp; c++)
            w[(size_t)i * ncomp + c] = vals[(size_t)(use ? use[i] : i) * TC_RBF_NCOMP + c];
    }
    for (int a = 0; a < 4; a++) {
        for (int b = 0; b < 4; b++)
            A[(size_t)(n + a) * nn + n + b] = 0;
        for (int c = 0; c < ncomp; c++)
            w[(size_t)(n + a) * ncomp + c] = 0;
    }
    lapack_int info = LAPACKE_dgesv(LAPACK_ROW_MAJOR, nn, ncomp, A, nn, piv, w, ncomp);
    free(A);
    free(piv);
    if (info != 0)
        return TC_ERR_NUMERIC;
    for (size_t i = 0; i < (size_t)nn * ncomp; i++)
        if (!isfinite(w[i]))
            return TC_ERR_NUMERIC;
    return TC_OK;
}

int tc_rbf_build(int kern, int n, const tc_vec3 *ctr, const double *vals, double shape, double h, tc_rbf *out)
{
    if (!out || !vals || !args_ok(kern, n, ctr, shape, h))
        return TC_ERR_ARG;
    memset(out, 0, sizeof *out);
    double *w = malloc((size_t)(n + 4) * TC_RBF_NCOMP * sizeof *w);
    if (!w)
        return TC_ERR_NOMEM;
    tc_vec3 m = mean_of(n, ctr);
    int rc = solve_weights(kern, n, ctr, NULL, vals, TC_RBF_NCOMP, kern == TC_RBF_MQ ? shape : 0, h, m, w);
    if (rc != TC_OK) {
        free(w);
        return rc;
    }
    return tc_rbf_adopt(kern, n, ctr, shape, h, w, out);
}

int tc_rbf_adopt(int kern, int n, const tc_vec3 *ctr, double shape, double h, double *w, tc_rbf *out)
{
    if (!out || !w || !args_ok(kern, n, ctr, shape, h))
        return TC_ERR_ARG;
    memset(out, 0, sizeof *out);
    out->kernel = kern;
    out->n = n;
    out->shape = kern == TC_RBF_MQ ? shape : 0;
    out->h = h;
    out->m = mean_of(n, ctr);
    out->ctr = ctr;
    out->w = w;
    return TC_OK;
}

void tc_rbf_fini(tc_rbf *r)
{
    if (!r)
        return;
    free(r->w);
    memset(r, 0, sizeof *r);
}

static void eval_w(int kern, int n, const tc_vec3 *ctr, const int *use, const double *w, int ncomp, double shape,
                   double h, tc_vec3 m, tc_vec3 p, double *out)
{
    const double ih = 1.0 / h;
    for (int c = 0; c < ncomp; c++)
        out[c] = 0;
    for (int i = 0; i < n; i++) {
        double phi = kernel(kern, tc_v3_norm(tc_v3_sub(p, ctr[use ? use[i] : i])) * ih, shape);
        const double *wi = w + (size_t)i * ncomp;
        for (int c = 0; c < ncomp; c++)
            out[c] += phi * wi[c];
    }
    tc_vec3 d = tc_v3_scale(tc_v3_sub(p, m), ih);
    double pr[4] = {1, d.x, d.y, d.z};
    for (int a = 0; a < 4; a++)
        for (int c = 0; c < ncomp; c++)
            out[c] += pr[a] * w[(size_t)(n + a) * ncomp + c];
}

void tc_rbf_eval(const tc_rbf *r, tc_vec3 p, double out[TC_RBF_NCOMP])
{
    eval_w(r->kernel, r->n, r->ctr, NULL, r->w, TC_RBF_NCOMP, r->shape, r->h, r->m, p, out);
}

int tc_rbf_choose_shape(const int dim[3], const tc_vec3 *ctr, const double *vals, double h, const double *cand,
                        int ncand, double *out_shape, double *out_score, double *out_scores)
{
    if (!dim || !ctr || !vals || !cand || ncand < 1 || !out_shape || !(h > 0))
        return TC_ERR_ARG;
    int n = dim[0] * dim[1] * dim[2];
    int *use = malloc((size_t)n * sizeof *use);
    double *w = malloc((size_t)(n + 4) * 3 * sizeof *w);
    if (!use || !w) {
        free(use);
        free(w);
        return TC_ERR_NOMEM;
    }
    int best = -1, rc = TC_OK;
    double best_score = INFINITY;
    for (int ci = 0; ci < ncand && rc == TC_OK; ci++) {
        double sse = 0;
        long cnt = 0;
        int failed = 0;
        for (int ax = 0; ax < 3 && !failed; ax++) {
            int L = dim[ax];
            if (L < 3)
                continue;
            int nplanes = L - 2 < 3 ? L - 2 : 3;
            for (int q = 0; q < nplanes && !failed; q++) {
                /* Interior planes spread evenly: 1 .. L-2. */
                int k = nplanes == 1 ? (L - 1) / 2 : 1 + (int)((long)q * (L - 3) / (nplanes - 1));
                int nu = 0;
                for (int v = 0; v < n; v++) {
                    int idx[3] = {v % dim[0], (v / dim[0]) % dim[1], v / (dim[0] * dim[1])};
                    if (idx[ax] != k)
                        use[nu++] = v;
                }
                tc_vec3 m = {0, 0, 0};
                for (int i = 0; i < nu; i++)
                    m = tc_v3_add(m, ctr[use[i]]);
                m = tc_v3_scale(m, 1.0 / nu);
                int r = solve_weights(TC_RBF_MQ, nu, ctr, use, vals, 3, cand[ci], h, m, w);
                if (r == TC_ERR_NOMEM) {
                    rc = r;
                    break;
                }
                if (r != TC_OK) {
                    failed = 1;
                    break;
                }
                for (int v = 0; v < n; v++) {
                    int idx[3] = {v % dim[0], (v / dim[0]) % dim[1], v / (dim[0] * dim[1])};
                    if (idx[ax] != k)
                        continue;
                    double f[3];
                    eval_w(TC_RBF_MQ, nu, ctr, use, w, 3, cand[ci], h, m, ctr[v], f);
                    for (int c = 0; c < 3; c++) {
                        double e = f[c] - vals[(size_t)v * TC_RBF_NCOMP + c];
                        sse += e * e;
                    }
                    cnt++;
                }
            }
        }
        double score = failed || cnt == 0 ? INFINITY : sqrt(sse / cnt);
        if (out_scores)
            out_scores[ci] = score;
        if (score < best_score) {
            best_score = score;
            best = ci;
        }
    }
    free(use);
    free(w);
    if (rc != TC_OK)
        return rc;
    if (best < 0) {
        /* No axis has an interior plane (a 2x2x2 grid) or every fit failed: the middle. */
        *out_shape = cand[ncand / 2];
        if (out_score)
            *out_score = 0;
        return TC_OK;
    }
    *out_shape = cand[best];
    if (out_score)
        *out_score = best_score;
    return TC_OK;
}
