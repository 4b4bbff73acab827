/* tcal-spline-oracle — test-only bridge from the spline module to the Python (scipy) oracle.
 *
 * Reads whitespace-separated tokens on stdin, writes %.17g numbers on stdout:
 *   1d N END  y[0..N-1]  Q x[0..Q-1]
 *      -> "coef" line with 4(N-1) numbers (interval i, t^0..t^3), then Q lines "x value d1"
 *   3d L M N NCOMP END  values[(i + L*(j + M*k))*NCOMP + comp]  Q (u v w) x Q
 *      -> "coef" line (tc_tricubic coef array as stored), then Q lines
 *         "value[0..NCOMP-1] jac[0..3*NCOMP-1]"
 * END is 0 (not-a-knot) or 1 (natural). Exit status 1 on malformed input, 2 on a library error.
 */
#include "core/spline.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int read_int(int *out)
{
    return scanf("%d", out) == 1 ? 0 : -1;
}

static int read_doubles(double *out, size_t n)
{
    for (size_t i = 0; i < n; i++)
        if (scanf("%lf", &out[i]) != 1)
            return -1;
    return 0;
}

static int run_1d(void)
{
    int n, end, q;
    if (read_int(&n) || read_int(&end) || n < 2 || n > 100000)
        return 1;
    double *y = malloc(sizeof(double) * n), *c = malloc(sizeof(double) * 4 * n),
           *work = malloc(sizeof(double) * 4 * n);
    int rc = 1;
    if (!y || !c || !work || read_doubles(y, (size_t)n))
        goto out;
    if (tc_spline1d(n, y, 1, end, c, work) != TC_OK) {
        rc = 2;
        goto out;
    }
    printf("coef");
    for (int i = 0; i < 4 * (n - 1); i++)
        printf(" %.17g", c[i]);
    printf("\n");
    if (read_int(&q) || q < 0)
        goto out;
    for (int i = 0; i < q; i++) {
        double x, d1;
        if (read_doubles(&x, 1))
            goto out;
        double v = tc_spline1d_eval(n, c, x, &d1);
        printf("%.17g %.17g %.17g\n", x, v, d1);
    }
    rc = 0;
out:
    free(y);
    free(c);
    free(work);
    return rc;
}

static int run_3d(void)
{
    int dim[3], nc, end, q;
    if (read_int(&dim[0]) || read_int(&dim[1]) || read_int(&dim[2]) || read_int(&nc) ||
        read_int(&end))
        return 1;
    for (int a = 0; a < 3; a++)
        if (dim[a] < 2 || dim[a] > 64)
            return 1;
    if (nc < 1 || nc > 16)
        return 1;
    size_t nv = (size_t)dim[0] * dim[1] * dim[2] * nc;
    double *vals = malloc(sizeof(double) * nv);
    tc_tricubic sp;
    memset(&sp, 0, sizeof sp);
    int rc = 1;
    if (!vals || read_doubles(vals, nv))
        goto out;
    if (tc_tricubic_build(dim, nc, vals, end, &sp) != TC_OK) {
        rc = 2;
        goto out;
    }
    size_t ncoef = (size_t)(dim[0] - 1) * (dim[1] - 1) * (dim[2] - 1) * nc * 64;
    printf("coef");
    for (size_t i = 0; i < ncoef; i++)
        printf(" %.17g", sp.coef[i]);
    printf("\n");
    if (read_int(&q) || q < 0)
        goto out;
    double out[16], jac[48];
    for (int i = 0; i < q; i++) {
        double uvw[3];
        if (read_doubles(uvw, 3))
            goto out;
        tc_tricubic_eval(&sp, uvw, out, jac);
        for (int c = 0; c < nc; c++)
            printf("%.17g ", out[c]);
        for (int c = 0; c < 3 * nc; c++)
            printf(c + 1 < 3 * nc ? "%.17g " : "%.17g\n", jac[c]);
    }
    rc = 0;
out:
    tc_tricubic_fini(&sp);
    free(vals);
    return rc;
}

int main(void)
{
    char mode[8];
    if (scanf("%7s", mode) != 1) {
        fprintf(stderr, "tcal-spline-oracle: expected '1d' or '3d' on stdin\n");
        return 1;
    }
    int rc;
    if (strcmp(mode, "1d") == 0)
        rc = run_1d();
    else if (strcmp(mode, "3d") == 0)
        rc = run_3d();
    else
        rc = 1;
    if (rc == 1)
        fprintf(stderr, "tcal-spline-oracle: malformed input (see the header comment)\n");
    else if (rc == 2)
        fprintf(stderr, "tcal-spline-oracle: library rejected the input\n");
    return rc;
}
