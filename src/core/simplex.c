/* simplex — Nelder-Mead in the form of Numerical Recipes' amoeba/amotry, with trial points
 * kept in a box by mirroring at its walls. */
#include "core/simplex.h"
#include "trackcal/calib.h"

#include <math.h>
#include <string.h>

typedef struct {
    int n;
    double (*f)(const double *x, void *ctx);
    void *ctx;
    const double *lo, *hi;
} problem;

static void project(const problem *pb, double *x)
{
    for (int d = 0; d < pb->n; d++) {
        if (pb->lo && x[d] < pb->lo[d])
            x[d] = pb->lo[d];
        if (pb->hi && x[d] > pb->hi[d])
            x[d] = pb->hi[d];
    }
}

/* Bring a trial point back by mirroring it at the wall it crossed (then clamping, for a
 * mirror image beyond the opposite wall). Plain projection would put every vertex that
 * overshoots exactly on the face; once all are there the simplex is flat and can never
 * leave the face again, even when the minimum is inside. */
static void mirror(const problem *pb, double *x)
{
    for (int d = 0; d < pb->n; d++) {
        if (pb->lo && x[d] < pb->lo[d])
            x[d] = 2 * pb->lo[d] - x[d];
        else if (pb->hi && x[d] > pb->hi[d])
            x[d] = 2 * pb->hi[d] - x[d];
    }
    project(pb, x);
}

static double cost(const problem *pb, const double *x)
{
    double v = pb->f(x, pb->ctx);
    return isfinite(v) ? v : INFINITY;   /* NaN must never win a comparison */
}

/* Move the worst vertex through the centroid of the others by factor fac (-1 reflect,
 * 2 expand, 0.5 contract); accept it if it improves on the worst. */
static double try_vertex(const problem *pb, double (*p)[TC_SIMPLEX_MAX_DIM], double *y,
                         const double *psum, int ihi, double fac)
{
    int n = pb->n;
    double trial[TC_SIMPLEX_MAX_DIM];
    double fac1 = (1 - fac) / n, fac2 = fac1 - fac;
    for (int d = 0; d < n; d++)
        trial[d] = psum[d] * fac1 - p[ihi][d] * fac2;
    mirror(pb, trial);
    double yt = cost(pb, trial);
    if (yt < y[ihi]) {
        y[ihi] = yt;
        memcpy(p[ihi], trial, sizeof(double) * n);
    }
    return yt;
}

int tc_simplex_minimize(int n, double (*f)(const double *x, void *ctx), void *ctx, double *x,
                        const double *step, const double *lo, const double *hi, int max_steps,
                        double ftol, double xtol, int *out_steps, double *out_fmin)
{
    if (n < 1 || n > TC_SIMPLEX_MAX_DIM || !f || !x || !step || max_steps < 0)
        return TC_ERR_ARG;
    for (int d = 0; d < n; d++)
        if (!isfinite(x[d]) || !isfinite(step[d]) || step[d] == 0 ||
            (lo && hi && !(lo[d] <= hi[d])))
            return TC_ERR_ARG;
    problem pb = {n, f, ctx, lo, hi};
    double p[TC_SIMPLEX_MAX_DIM + 1][TC_SIMPLEX_MAX_DIM];
    double y[TC_SIMPLEX_MAX_DIM + 1];

    memcpy(p[0], x, sizeof(double) * n);
    project(&pb, p[0]);
    for (int i = 1; i <= n; i++) {
        int d = i - 1;
        memcpy(p[i], p[0], sizeof(double) * n);
        p[i][d] += step[d];
        project(&pb, p[i]);
        /* At a bound the offset would collapse: go the other way (or as far as allowed). */
        double room = p[i][d] - p[0][d];
        if (fabs(room) < 0.5 * fabs(step[d])) {
            double other = p[0][d] - step[d];
            p[i][d] = other;
            project(&pb, p[i]);
            if (fabs(p[i][d] - p[0][d]) < fabs(room))
                p[i][d] = p[0][d] + room;
        }
    }
    for (int i = 0; i <= n; i++)
        y[i] = cost(&pb, p[i]);

    int steps = 0, converged = 0, ilo = 0;
    for (;;) {
        int ihi, inhi;
        ilo = 0;
        if (y[0] > y[1]) { ihi = 0; inhi = 1; } else { ihi = 1; inhi = 0; }
        for (int i = 0; i <= n; i++) {
            if (y[i] <= y[ilo])
                ilo = i;
            if (y[i] > y[ihi]) {
                inhi = ihi;
                ihi = i;
            } else if (y[i] > y[inhi] && i != ihi) {
                inhi = i;
            }
        }
        double extent = 0;
        for (int i = 0; i <= n; i++)
            for (int d = 0; d < n; d++) {
                double e = fabs(p[i][d] - p[ilo][d]);
                if (e > extent)
                    extent = e;
            }
        if (y[ihi] - y[ilo] <= ftol && extent <= xtol) {
            converged = 1;
            break;
        }
        if (steps >= max_steps)
            break;
        steps++;

        double psum[TC_SIMPLEX_MAX_DIM] = {0};
        for (int i = 0; i <= n; i++)
            for (int d = 0; d < n; d++)
                psum[d] += p[i][d];
        double yt = try_vertex(&pb, p, y, psum, ihi, -1.0);
        /* Strict: on a plateau (ties at the rounding floor) expanding changes nothing and
         * would loop forever; contracting/shrinking still closes the simplex. */
        if (yt < y[ilo]) {
            for (int d = 0; d < n; d++)
                psum[d] = 0;
            for (int i = 0; i <= n; i++)
                for (int d = 0; d < n; d++)
                    psum[d] += p[i][d];
            try_vertex(&pb, p, y, psum, ihi, 2.0);
        } else if (yt >= y[inhi]) {
            double ysave = y[ihi];
            for (int d = 0; d < n; d++)
                psum[d] = 0;
            for (int i = 0; i <= n; i++)
                for (int d = 0; d < n; d++)
                    psum[d] += p[i][d];
            yt = try_vertex(&pb, p, y, psum, ihi, 0.5);
            if (yt >= ysave) {
                /* Nothing along that line helps: shrink everything toward the best. */
                for (int i = 0; i <= n; i++) {
                    if (i == ilo)
                        continue;
                    for (int d = 0; d < n; d++)
                        p[i][d] = 0.5 * (p[i][d] + p[ilo][d]);
                    y[i] = cost(&pb, p[i]);
                }
            }
        }
    }
    memcpy(x, p[ilo], sizeof(double) * n);
    if (out_steps)
        *out_steps = steps;
    if (out_fmin)
        *out_fmin = y[ilo];
    return converged;
}
