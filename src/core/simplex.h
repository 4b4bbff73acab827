/* simplex — bounded downhill simplex (Nelder-Mead, Numerical Recipes' amoeba) for small
 * problems: n <= TC_SIMPLEX_MAX_DIM, no allocation, a hard cap on the number of steps.
 * Used by level 1 (rigid fit over Euler angles) and level 3 (eq. 8 inverse). */
#ifndef TC_SIMPLEX_H
#define TC_SIMPLEX_H

#define TC_SIMPLEX_MAX_DIM 6

/* Minimize f over x in the box [lo, hi] (either bound array may be NULL: unbounded).
 * x: in the start (clamped into the box), out the best vertex found.
 * step: initial simplex offsets (nonzero), vertex i+1 = x + step[i] e_i (taken the other way, or
 *       shortened, when that leaves the box). Trial points outside the box are mirrored
 *       back in at the wall they crossed (clamped if still outside).
 * One step = one reflection with its expansion/contraction (and, rarely, a shrink of the
 * whole simplex: n extra evaluations), so a step costs 1 to n+2 evaluations of f.
 * Converged when, over the simplex, (f_max - f_min) <= ftol (absolute) and every vertex
 * lies within xtol of the best one in every coordinate. Non-finite f counts as +inf.
 * Returns 1 converged, 0 step cap (max_steps) reached, TC_ERR_ARG for bad arguments.
 * out_steps and out_fmin may be NULL. */
int tc_simplex_minimize(int n, double (*f)(const double *x, void *ctx), void *ctx, double *x,
                        const double *step, const double *lo, const double *hi, int max_steps,
                        double ftol, double xtol, int *out_steps, double *out_fmin);

#endif
