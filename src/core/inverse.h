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
 * residual < rtol * 1e-3. Defaults used by the pipeline: ptol 1e-7, rtol 1e-9 x cell size. */
typedef struct {
    int max_steps;
    double ptol;
    double rtol;
    double margin;     /* how far outside the domain a root may lie (cells), e.g. 0.01 */
} tc_inverse_params;

#define TC_NEWTON_DEFAULT_STEPS 20
#define TC_SIMPLEX_DEFAULT_STEPS 200

/* Gauss-Newton with the analytic Jacobian, step halving when the residual grows. */
int tc_inverse_newton(const tc_tricubic *spline, tc_vec3 p, const double uvw0[3],
                      const tc_inverse_params *prm, tc_inverse_result *out);
/* Bounded downhill simplex (Nelder-Mead) minimizing |p - s(u,v,w)|^2 (eq. 8), started at
 * uvw0 with an initial simplex of size 0.1 cells (the paper's method). */
int tc_inverse_simplex(const tc_tricubic *spline, tc_vec3 p, const double uvw0[3],
                       const tc_inverse_params *prm, tc_inverse_result *out);

#endif
