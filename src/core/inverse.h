/* inverse — find (u,v,w) with s(u,v,w) = p for the level-3 spline model, with a bounded
 * number of steps for real-time use. Both solvers stay inside the parameter box
 * [-margin, dim-1+margin] per axis, allocate nothing, and report convergence. */
#ifndef TC_INVERSE_H
#define TC_INVERSE_H

#include "core/spline.h"

typedef struct {
    double uvw[3];     /* best parameter found */
    double residual;   /* |s(uvw) - p| */
    int steps;         /* iterations (Newton) or simplex steps taken */
    int converged;     /* 1 if the stopping test was met within the cap */
} tc_inverse_result;

/* Stopping test: parameter step < ptol (cells) and residual < rtol (position units), or the
 * residual < rtol * 1e-3. Newton: ptol 1e-7 (or less), rtol 1e-9 x cell size; it meets that
 * in ~3 steps from 0.05 cell. The simplex needs ~112 steps for those values; with ptol 1e-5
 * and rtol 1e-5 x cell it stops after ~59 (>= 99% within a cap of 80) and still agrees with
 * Newton to 1e-4 cell (bench/bench_level3). */
typedef struct {
    int max_steps;
    double ptol;
    double rtol;
    double margin;     /* how far outside the domain a root may lie (cells), e.g. 0.01 */
} tc_inverse_params;

#define TC_NEWTON_DEFAULT_STEPS 20
/* Simplex: the smallest cap (in steps of 25) at which every in-grid sample both meets the
 * stopping test at the pipeline's simplex tolerance (1e-6 cell, calib.c) and agrees with
 * Newton to 1e-4 cell: bench/bench_calib, 20000 samples of a warped 7x5x3 grid, mean 75
 * steps (cap 75: 54%, cap 100: 100%). */
#define TC_SIMPLEX_DEFAULT_STEPS 100

/* Both: prm->max_steps <= 0 means the solver's default cap. uvw0 is clamped into the box
 * first. Return TC_OK (the outcome is in out) or TC_ERR_ARG (NULL pointer, ncomp != 3,
 * negative tolerance or margin). */

/* Gauss-Newton with the analytic Jacobian. Safeguards: steps longer than 1 cell are
 * shortened, every trial is clamped into the box, the step is halved until |r| drops, and
 * a (near-)singular Jacobian gives a Levenberg-damped step. When |r| cannot be lowered
 * (a fold's least-squares minimum, a root outside the box) it stops, not converged. One
 * step = one Jacobian solve. */
int tc_inverse_newton(const tc_tricubic *spline, tc_vec3 p, const double uvw0[3],
                      const tc_inverse_params *prm, tc_inverse_result *out);
/* Bounded downhill simplex (Nelder-Mead) minimizing |p - s(u,v,w)|^2 (eq. 8), started at
 * uvw0 with an initial simplex of size 0.1 cells (the paper's method). Simplex stop test:
 * vertices within ptol of the best and squared residuals within (rtol/2)^2. A simplex that
 * stops short of the solver's test, or runs 40 steps without meeting its own, is restarted
 * at its best point with offsets sized by residual/slope, within the same cap. Steps are simplex steps (1 to 5 evaluations each; see core/simplex.h). */
int tc_inverse_simplex(const tc_tricubic *spline, tc_vec3 p, const double uvw0[3],
                       const tc_inverse_params *prm, tc_inverse_result *out);

#endif
