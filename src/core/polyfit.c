/* polyfit — capped-degree least-squares polynomial baseline. */
#include "core/polyfit.h"

#include "core/tcmath.h"

#include <stdlib.h>
#include <string.h>

int tc_polyfit_setup(const int dim[3], const tc_vec3 *pts, int degree, tc_polyfit *f)
{
    if (!dim || !pts || !f || degree < 1 || degree > TC_POLY_MAXDEG)
        return TC_ERR_ARG;
    memset(f, 0, sizeof *f);
    f->degree = degree;
    int n = dim[0] * dim[1] * dim[2];
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (int v = 0; v < n; v++) {
        for (int a = 0; a < 3; a++) {
            lo[a] = fmin(lo[a], tc_v3_at(pts[v], a));
            hi[a] = fmax(hi[a], tc_v3_at(pts[v], a));
        }
    }
    for (int a = 0; a < 3; a++) {
        f->cap[a] = dim[a] - 1 < degree ? dim[a] - 1 : degree;
        f->mid[a] = (lo[a] + hi[a]) / 2;
        f->half[a] = (hi[a] - lo[a]) / 2;
        if (!(f->half[a] > 0) || !isfinite(f->half[a]))
            return TC_ERR_GRID;
    }
    for (int d = 0; d <= degree; d++)
        for (int a = d; a >= 0; a--)
            for (int b = d - a; b >= 0; b--) {
                int c = d - a - b;
                if (a > f->cap[0] || b > f->cap[1] || c > f->cap[2])
                    continue;
                f->exps[f->nterms][0] = a;
                f->exps[f->nterms][1] = b;
                f->exps[f->nterms][2] = c;
                f->nterms++;
            }
    return f->nterms <= n ? TC_OK : TC_ERR_GRID;
}

void tc_polyfit_row(const tc_polyfit *f, tc_vec3 p, double *row)
{
    double pw[3][TC_POLY_MAXDEG + 1];
    for (int a = 0; a < 3; a++) {
        double s = (tc_v3_at(p, a) - f->mid[a]) / f->half[a];
        pw[a][0] = 1;
        for (int e = 1; e <= TC_POLY_MAXDEG; e++)
            pw[a][e] = pw[a][e - 1] * s;
    }
    for (int t = 0; t < f->nterms; t++)
        row[t] = pw[0][f->exps[t][0]] * pw[1][f->exps[t][1]] * pw[2][f->exps[t][2]];
}

int tc_polyfit_build(const int dim[3], const tc_vec3 *pts, const double *vals, int degree, tc_polyfit *f)
{
    int rc = tc_polyfit_setup(dim, pts, degree, f);
    if (rc != TC_OK)
        return rc;
    int n = dim[0] * dim[1] * dim[2], nt = f->nterms;
    double *A = malloc((size_t)n * nt * sizeof *A), *B = malloc((size_t)n * TC_POLY_NCOMP * sizeof *B);
    if (!A || !B) {
        free(A);
        free(B);
        return TC_ERR_NOMEM;
    }
    for (int v = 0; v < n; v++) {
        tc_polyfit_row(f, pts[v], A + (size_t)v * nt);
        memcpy(B + (size_t)v * TC_POLY_NCOMP, vals + (size_t)v * TC_POLY_NCOMP, TC_POLY_NCOMP * sizeof *B);
    }
    rc = tc_lstsq(n, nt, A, B, TC_POLY_NCOMP) == 0 ? TC_OK : TC_ERR_NUMERIC;
    if (rc == TC_OK) {
        memcpy(f->coef, B, (size_t)nt * TC_POLY_NCOMP * sizeof *B);
        for (int i = 0; i < nt * TC_POLY_NCOMP; i++)
            if (!isfinite(f->coef[i]))
                rc = TC_ERR_NUMERIC;
    }
    free(A);
    free(B);
    return rc;
}

void tc_polyfit_eval(const tc_polyfit *f, tc_vec3 p, double out[TC_POLY_NCOMP])
{
    double row[TC_POLY_MAXTERMS];
    tc_polyfit_row(f, p, row);
    for (int c = 0; c < TC_POLY_NCOMP; c++)
        out[c] = 0;
    for (int t = 0; t < f->nterms; t++)
        for (int c = 0; c < TC_POLY_NCOMP; c++)
            out[c] += row[t] * f->coef[t * TC_POLY_NCOMP + c];
}
