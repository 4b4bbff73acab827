/* spline — level 3 (Borst Section 2.3): de Boor CUBSPL-style cubic interpolating splines on
 * uniform knots x = 0, 1, ..., n-1 and their tensor product s(u,v,w), stored as per-cell
 * tricubic polynomial coefficients computed at build time.
 */
#ifndef TC_SPLINE_H
#define TC_SPLINE_H

#include "trackcal/calib.h"

/* 1-D interpolating cubic spline through y[0], y[stride], ..., y[(n-1)*stride] at x = 0..n-1.
 * end: TC_END_NOT_A_KNOT (n = 2: the line, n = 3: the parabola) or TC_END_NATURAL.
 * out_c[4*i + d] is the coefficient of t^d on interval i (t = x - i in [0,1]), i < n-1.
 * work: at least 4*n doubles. Returns TC_OK or TC_ERR_ARG (n < 2, stride < 1, bad end). */
int tc_spline1d(int n, const double *y, int stride, int end, double *out_c, double *work);
/* Value (and first derivative, if out_d1) at x of the spline with coefficients c from
 * tc_spline1d; the interval is clamped to [0, n-2], the edge polynomials extrapolate. */
double tc_spline1d_eval(int n, const double *c, double x, double *out_d1);

/* Tricubic tensor-product spline with ncomp output components. */
typedef struct {
    int dim[3];      /* grid points per axis (>= 2) */
    int ncomp;       /* components (3 for positions, 4 for quaternions) */
    int end;         /* enum tc_spline_end */
    double *coef;    /* per cell c = i + (l-1)*(j + (m-1)*k): ncomp * 64 doubles,
                        coef[(c*ncomp + comp)*64 + a + 4*b + 16*g] multiplies tu^a tv^b tw^g */
} tc_tricubic;

/* values[v*ncomp + comp] at grid point v = i + l*(j + m*k). Allocates; returns TC_OK,
 * TC_ERR_ARG (dims < 2 or > 4096, ncomp outside 1..16, bad end) or TC_ERR_NOMEM. */
int tc_tricubic_build(const int dim[3], int ncomp, const double *values, int end,
                      tc_tricubic *out_spline);
void tc_tricubic_fini(tc_tricubic *spline);

/* Evaluate at parameter (u,v,w) (clamped to the domain [0,l-1]x[0,m-1]x[0,n-1] for the cell
 * choice; the cell polynomial is extrapolated beyond it). out gets ncomp values; jac
 * (ncomp x 3, row-major, d out[c] / d u_a) may be NULL. No allocation. */
void tc_tricubic_eval(const tc_tricubic *spline, const double uvw[3], double *out, double *jac);

/* Trilinear interpolation of vertex values (ncomp per vertex) at uvw, inside the domain. */
void tc_trilinear_eval(const int dim[3], int ncomp, const double *values, const double uvw[3],
                       double *out);

/* Count folded cells: the Jacobian determinant, sampled at the 27 points of a 3x3x3
 * lattice per cell (faces included, from the cell's own polynomial), is somewhere zero or
 * of the opposite sign to the grid's overall orientation (sign of the sum over all samples).
 * That covers a sign change inside a cell and a cell turned inside out. Writes up to max
 * (i,j,k) to out_cells (may be NULL); returns the count, or TC_ERR_ARG unless ncomp == 3. */
int tc_tricubic_folded_cells(const tc_tricubic *spline, int (*out_cells)[3], int max);

#endif
