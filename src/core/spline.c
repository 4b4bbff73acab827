/* spline — cubic interpolating splines on uniform knots (de Boor's CUBSPL construction:
 * solve a tridiagonal system for the knot slopes, then Hermite coefficients per interval)
 * and their tensor product, precomputed as per-cell tricubic polynomials. */
#include "core/spline.h"
#include "core/tcmath.h"

#include <stdlib.h>
#include <string.h>

/* Knot slopes s[0..n-1] of the interpolating spline with h = 1; m[i] = y[i+1] - y[i].
 * Rows: s[i-1] + 4 s[i] + s[i+1] = 3 (m[i-1] + m[i]) inside, plus the end conditions.
 * The not-a-knot rows are the ones scipy and CUBSPL use (third-derivative continuity at
 * x = 1 and x = n-2, eliminated into a tridiagonal form). No pivoting is needed: the
 * matrix is diagonally dominant apart from the first and last row, whose elimination
 * leaves pivots >= 1/3. */
static void knot_slopes(int n, const double *m, int end, double *s, double *diag, double *sup)
{
    if (n == 2) {
        s[0] = s[1] = m[0];
        return;
    }
    if (n == 3 && end == TC_END_NOT_A_KNOT) {
        /* Both conditions at the single interior knot: the parabola through 3 points. */
        double c2 = (m[1] - m[0]) / 2;
        s[0] = m[0] - c2;
        s[1] = s[0] + 2 * c2;
        s[2] = s[0] + 4 * c2;
        return;
    }
    /* Row i: sub[i] s[i-1] + diag[i] s[i] + sup[i] s[i+1] = s[i] (rhs held in s). */
    double sub_last;
    if (end == TC_END_NATURAL) {
        diag[0] = 2; sup[0] = 1; s[0] = 3 * m[0];
        diag[n - 1] = 2; sub_last = 1; s[n - 1] = 3 * m[n - 2];
    } else {
        diag[0] = 1; sup[0] = 2; s[0] = (5 * m[0] + m[1]) / 2;
        diag[n - 1] = 1; sub_last = 2; s[n - 1] = (m[n - 3] + 5 * m[n - 2]) / 2;
    }
    for (int i = 1; i < n - 1; i++) {
        diag[i] = 4;
        sup[i] = 1;
        s[i] = 3 * (m[i - 1] + m[i]);
    }
    /* Forward elimination (every interior sub-diagonal is 1). */
    for (int i = 1; i < n; i++) {
        double sub = (i == n - 1) ? sub_last : 1.0;
        double f = sub / diag[i - 1];
        diag[i] -= f * sup[i - 1];
        s[i] -= f * s[i - 1];
    }
    s[n - 1] /= diag[n - 1];
    for (int i = n - 2; i >= 0; i--)
        s[i] = (s[i] - sup[i] * s[i + 1]) / diag[i];
}

int tc_spline1d(int n, const double *y, int stride, int end, double *out_c, double *work)
{
    if (n < 2 || !y || !out_c || !work || stride < 1 ||
        (end != TC_END_NOT_A_KNOT && end != TC_END_NATURAL))
        return TC_ERR_ARG;
    double *m = work, *s = work + n, *diag = work + 2 * n, *sup = work + 3 * n;
    for (int i = 0; i < n - 1; i++)
        m[i] = y[(size_t)(i + 1) * stride] - y[(size_t)i * stride];
    knot_slopes(n, m, end, s, diag, sup);
    for (int i = 0; i < n - 1; i++) {
        double *c = out_c + 4 * i;
        c[0] = y[(size_t)i * stride];
        c[1] = s[i];
        c[2] = 3 * m[i] - 2 * s[i] - s[i + 1];
        c[3] = s[i] + s[i + 1] - 2 * m[i];
    }
    return TC_OK;
}

/* Cell index and local coordinate along one axis of n points; t may leave [0,1]. */
static inline int cell_of(double x, int n, double *out_t)
{
    int i;
    if (!(x >= 0))
        i = 0;               /* also NaN: stay in a valid cell, t carries the NaN */
    else if (x >= n - 2)
        i = n - 2;
    else
        i = (int)x;
    *out_t = x - i;
    return i;
}

double tc_spline1d_eval(int n, const double *c, double x, double *out_d1)
{
    double t;
    const double *ci = c + 4 * cell_of(x, n, &t);
    if (out_d1)
        *out_d1 = ci[1] + t * (2 * ci[2] + t * 3 * ci[3]);
    return ci[0] + t * (ci[1] + t * (ci[2] + t * ci[3]));
}

/* Replace the node values along one axis of a (nx, ny, nz) block, for each of ncomp
 * blocks, by the spline coefficients (4 per interval), turning that axis' length from
 * N into 4 (N - 1). src and dst are distinct. */
static int spline_axis(const double *src, double *dst, const int len[3], int ncomp, int axis,
                       int end, double *line, double *work)
{
    int N = len[axis];
    int out_len[3] = {len[0], len[1], len[2]};
    out_len[axis] = 4 * (N - 1);
    size_t in_stride[3] = {1, (size_t)len[0], (size_t)len[0] * len[1]};
    size_t out_stride[3] = {1, (size_t)out_len[0], (size_t)out_len[0] * out_len[1]};
    size_t in_block = in_stride[2] * len[2], out_block = out_stride[2] * out_len[2];
    int a1 = (axis + 1) % 3, a2 = (axis + 2) % 3;
    for (int comp = 0; comp < ncomp; comp++) {
        const double *sb = src + comp * in_block;
        double *db = dst + comp * out_block;
        for (int q = 0; q < len[a2]; q++) {
            for (int r = 0; r < len[a1]; r++) {
                const double *sl = sb + q * in_stride[a2] + r * in_stride[a1];
                int rc = tc_spline1d(N, sl, (int)in_stride[axis], end, line, work);
                if (rc != TC_OK)
                    return rc;
                double *dl = db + q * out_stride[a2] + r * out_stride[a1];
                for (int e = 0; e < 4 * (N - 1); e++)
                    dl[e * out_stride[axis]] = line[e];
            }
        }
    }
    return TC_OK;
}

int tc_tricubic_build(const int dim[3], int ncomp, const double *values, int end,
                      tc_tricubic *out_spline)
{
    if (!dim || !values || !out_spline || ncomp < 1 || ncomp > 16 ||
        (end != TC_END_NOT_A_KNOT && end != TC_END_NATURAL))
        return TC_ERR_ARG;
    memset(out_spline, 0, sizeof *out_spline);
    for (int a = 0; a < 3; a++)
        if (dim[a] < 2 || dim[a] > 4096)
            return TC_ERR_ARG;
    int l = dim[0], m = dim[1], n = dim[2];
    size_t npts = (size_t)l * m * n;
    size_t ncells = (size_t)(l - 1) * (m - 1) * (n - 1);
    size_t big = ncells * 64 * ncomp;      /* size of the fully expanded array */
    int maxn = l > m ? (l > n ? l : n) : (m > n ? m : n);

    double *a = malloc(big * sizeof *a);
    double *b = malloc(big * sizeof *b);
    double *line = malloc((size_t)(8 * maxn) * sizeof *line);
    double *coef = malloc(big * sizeof *coef);
    int rc = TC_ERR_NOMEM;
    if (!a || !b || !line || !coef)
        goto out;

    /* values are vertex-major (comp fastest); the axis passes want one block per comp. */
    for (size_t v = 0; v < npts; v++)
        for (int comp = 0; comp < ncomp; comp++)
            a[comp * npts + v] = values[v * ncomp + comp];

    /* The interpolation operator is the tensor product of the 1-D (linear) operators, so
     * applying it along u, then v, then w to the coefficient arrays gives the tricubic
     * coefficients: axis lengths go N -> 4(N-1) as node index becomes (cell, power). */
    int len[3] = {l, m, n};
    double *work = line + 4 * maxn;
    if ((rc = spline_axis(a, b, len, ncomp, 0, end, line, work)) != TC_OK)
        goto out;
    len[0] = 4 * (l - 1);
    if ((rc = spline_axis(b, a, len, ncomp, 1, end, line, work)) != TC_OK)
        goto out;
    len[1] = 4 * (m - 1);
    if ((rc = spline_axis(a, b, len, ncomp, 2, end, line, work)) != TC_OK)
        goto out;
    len[2] = 4 * (n - 1);

    /* Regroup b[comp][4k+g][4j+bb][4i+aa] into per-cell blocks of 64. */
    size_t s1 = (size_t)len[0], s2 = (size_t)len[0] * len[1];
    for (int k = 0; k < n - 1; k++)
        for (int j = 0; j < m - 1; j++)
            for (int i = 0; i < l - 1; i++) {
                size_t c = i + (size_t)(l - 1) * (j + (size_t)(m - 1) * k);
                for (int comp = 0; comp < ncomp; comp++) {
                    double *dst = coef + (c * ncomp + comp) * 64;
                    const double *src = b + comp * (big / ncomp);
                    for (int g = 0; g < 4; g++)
                        for (int bb = 0; bb < 4; bb++)
                            for (int aa = 0; aa < 4; aa++)
                                dst[aa + 4 * bb + 16 * g] =
                                    src[(4 * k + g) * s2 + (4 * j + bb) * s1 + 4 * i + aa];
                }
            }
    out_spline->dim[0] = l;
    out_spline->dim[1] = m;
    out_spline->dim[2] = n;
    out_spline->ncomp = ncomp;
    out_spline->end = end;
    out_spline->coef = coef;
    coef = NULL;
    rc = TC_OK;
out:
    free(a);
    free(b);
    free(line);
    free(coef);
    return rc;
}

void tc_tricubic_fini(tc_tricubic *spline)
{
    if (!spline)
        return;
    free(spline->coef);
    memset(spline, 0, sizeof *spline);
}

/* Value and (optionally) the Jacobian of one cell's polynomials at local (tu, tv, tw).
 * Contracted along w first: coef[a + 4b + 16g] for one g is 16 contiguous numbers, so each
 * Horner step is one vectorizable sweep; then along v (4 contiguous), then u. */
static inline void eval_cell(const double *cc, int nc, double tu, double tv, double tw,
                             double *out, double *jac)
{
    for (int comp = 0; comp < nc; comp++, cc += 64) {
        double f[16], fw[16];
        for (int r = 0; r < 16; r++) {
            f[r] = cc[r] + tw * (cc[16 + r] + tw * (cc[32 + r] + tw * cc[48 + r]));
            fw[r] = cc[16 + r] + tw * (2 * cc[32 + r] + tw * 3 * cc[48 + r]);
        }
        double g[4], gw[4], gv[4];
        for (int a = 0; a < 4; a++) {
            g[a] = f[a] + tv * (f[4 + a] + tv * (f[8 + a] + tv * f[12 + a]));
            gw[a] = fw[a] + tv * (fw[4 + a] + tv * (fw[8 + a] + tv * fw[12 + a]));
            gv[a] = f[4 + a] + tv * (2 * f[8 + a] + tv * 3 * f[12 + a]);
        }
        out[comp] = g[0] + tu * (g[1] + tu * (g[2] + tu * g[3]));
        if (jac) {
            double *jr = jac + 3 * comp;
            jr[0] = g[1] + tu * (2 * g[2] + tu * 3 * g[3]);
            jr[1] = gv[0] + tu * (gv[1] + tu * (gv[2] + tu * gv[3]));
            jr[2] = gw[0] + tu * (gw[1] + tu * (gw[2] + tu * gw[3]));
        }
    }
}

static inline const double *cell_coef(const tc_tricubic *spline, int i, int j, int k)
{
    const int *d = spline->dim;
    size_t cell = i + (size_t)(d[0] - 1) * (j + (size_t)(d[1] - 1) * k);
    return spline->coef + cell * spline->ncomp * 64;
}

void tc_tricubic_eval(const tc_tricubic *spline, const double uvw[3], double *out, double *jac)
{
    const int *d = spline->dim;
    double tu, tv, tw;
    int i = cell_of(uvw[0], d[0], &tu);
    int j = cell_of(uvw[1], d[1], &tv);
    int k = cell_of(uvw[2], d[2], &tw);
    eval_cell(cell_coef(spline, i, j, k), spline->ncomp, tu, tv, tw, out, jac);
}

static inline double clampd(double x, double lo, double hi)
{
    return x < lo ? lo : (x > hi ? hi : x);
}

void tc_trilinear_eval(const int dim[3], int ncomp, const double *values, const double uvw[3],
                       double *out)
{
    double t[3];
    int c[3];
    for (int a = 0; a < 3; a++) {
        double x = clampd(uvw[a], 0, dim[a] - 1);
        if (x != x)
            x = 0;
        c[a] = cell_of(x, dim[a], &t[a]);
    }
    size_t sj = (size_t)dim[0], sk = (size_t)dim[0] * dim[1];
    size_t base = c[0] + sj * c[1] + sk * c[2];
    for (int comp = 0; comp < ncomp; comp++)
        out[comp] = 0;
    for (int corner = 0; corner < 8; corner++) {
        int di = corner & 1, dj = (corner >> 1) & 1, dk = (corner >> 2) & 1;
        double wgt = (di ? t[0] : 1 - t[0]) * (dj ? t[1] : 1 - t[1]) * (dk ? t[2] : 1 - t[2]);
        const double *v = values + (base + di + sj * dj + sk * dk) * ncomp;
        for (int comp = 0; comp < ncomp; comp++)
            out[comp] += wgt * v[comp];
    }
}

int tc_tricubic_folded_cells(const tc_tricubic *spline, int (*out_cells)[3], int max)
{
    if (!spline || spline->ncomp != 3 || !spline->coef)
        return TC_ERR_ARG;
    const int *d = spline->dim;
    /* The grid's orientation: sign of the determinant summed over all samples. A cell is
     * folded when any of its samples is zero or of the other sign — a sign change inside
     * the cell, or a whole cell turned inside out. */
    double total = 0;
    int pass, nfold = 0;
    for (pass = 0; pass < 2; pass++) {
        double sign = total >= 0 ? 1 : -1;
        for (int k = 0; k < d[2] - 1; k++)
            for (int j = 0; j < d[1] - 1; j++)
                for (int i = 0; i < d[0] - 1; i++) {
                    int bad = 0;
                    const double *cc = cell_coef(spline, i, j, k);
                    for (int s = 0; s < 27 && !bad; s++) {
                        double val[3], J[9];
                        eval_cell(cc, 3, 0.5 * (s % 3), 0.5 * ((s / 3) % 3), 0.5 * (s / 9), val,
                                  J);
                        double det = tc_m3_det(J);
                        if (pass == 0)
                            total += det;
                        else if (!(det * sign > 0))
                            bad = 1;
                    }
                    if (pass == 1 && bad) {
                        if (out_cells && nfold < max) {
                            out_cells[nfold][0] = i;
                            out_cells[nfold][1] = j;
                            out_cells[nfold][2] = k;
                        }
                        nfold++;
                    }
                }
    }
    return nfold;
}
