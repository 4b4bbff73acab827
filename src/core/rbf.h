/* rbf — radial-basis scattered-data interpolation of the level-1 corrections.
 *
 * f(p) = sum_i w_i phi(|p - x_i| / h) + a0 + a . (p - m) / h, exact at the centres x_i, with
 * sum w_i = 0 and sum w_i (x_i - m) = 0 (the saddle-point system, solved once with LAPACK).
 * h is the grid's mean cell edge, m the centres' mean, so shapes are in cells.
 *   TC_RBF_MQ   Hardy multiquadric phi(r) = sqrt(r^2 + c^2)
 *   TC_RBF_TPS  polyharmonic r^3 (the 3-D thin-plate kernel), no shape parameter
 * Components: 3 error-vector, 4 sign-aligned error-quaternion (renormalized by the caller).
 * Per sample: n kernel evaluations (n = grid points; 105 on a 7x5x3 grid, 585 on 13x9x5).
 */
#ifndef TC_RBF_H
#define TC_RBF_H

#include "trackcal/calib.h"

#define TC_RBF_NCOMP 7
enum tc_rbf_kernel { TC_RBF_MQ = 0, TC_RBF_TPS = 1 };

typedef struct {
    int kernel;         /* enum tc_rbf_kernel */
    int n;              /* centres */
    double shape;       /* MQ c in cells (0 for TPS) */
    double h;           /* length unit (cell edge) */
    double score;       /* hold-out RMS position error of the chosen shape (0 if not chosen) */
    tc_vec3 m;          /* centres' mean */
    const tc_vec3 *ctr; /* borrowed: the centres */
    double *w;          /* (n + 4) * TC_RBF_NCOMP: kernel weights, then [1, x, y, z] terms */
} tc_rbf;

/* Fit to vals[i*TC_RBF_NCOMP + comp] at centres ctr[0..n). Allocates w; TC_OK, TC_ERR_ARG,
 * TC_ERR_NOMEM or TC_ERR_NUMERIC (singular system). */
int tc_rbf_build(int kernel, int n, const tc_vec3 *ctr, const double *vals, double shape, double h,
                 tc_rbf *out_rbf);
/* Adopt stored weights (the blob loader): w is taken over. */
int tc_rbf_adopt(int kernel, int n, const tc_vec3 *ctr, double shape, double h, double *w, tc_rbf *out_rbf);
void tc_rbf_fini(tc_rbf *rbf);
/* Value at p; no allocation. */
void tc_rbf_eval(const tc_rbf *rbf, tc_vec3 p, double out[TC_RBF_NCOMP]);

/* Shape choice for the multiquadric on a grid (dim, point index i + l*(j + m*k)): hold out
 * whole interior grid planes (up to 3 per axis with >= 3 layers), fit the rest, score the RMS
 * of the held-out error vectors; the candidate with the lowest score wins (a tie keeps the
 * smaller c). Leave-one-out at nodes is not used: on a 3-layer grid it rewards kernels that
 * are flat between layers. out_scores may be NULL, else gets ncand entries. */
int tc_rbf_choose_shape(const int dim[3], const tc_vec3 *ctr, const double *vals, double h,
                        const double *cand, int ncand, double *out_shape, double *out_score,
                        double *out_scores);

#endif
