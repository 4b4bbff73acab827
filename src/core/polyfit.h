/* polyfit — least-squares polynomial of the level-1 corrections in tracked coordinates
 * (a baseline for comparison). Monomials x^a y^b z^c with a + b + c <= degree and each power
 * capped at points-per-axis - 1 (a 3-layer grid gets at most quadratic terms in z), in
 * normalized coordinates x' = (x - mid) / half (the tracked grid's bounding box centre and
 * half extent per axis). Monomials are ordered by total degree, then a descending, then b
 * descending. Components as rbf: 3 error vector + 4 error quaternion. Fixed size, no heap.
 */
#ifndef TC_POLYFIT_H
#define TC_POLYFIT_H

#include "trackcal/calib.h"

#define TC_POLY_MAXDEG 4
#define TC_POLY_MAXTERMS 35
#define TC_POLY_NCOMP 7

typedef struct {
    int degree;
    int cap[3];
    int nterms;
    int exps[TC_POLY_MAXTERMS][3];
    double mid[3], half[3];
    double coef[TC_POLY_MAXTERMS * TC_POLY_NCOMP]; /* coef[t*7 + comp] */
} tc_polyfit;

/* Monomials and normalization for this grid (everything but coef). TC_ERR_ARG on bad degree,
 * TC_ERR_GRID on a flat box. */
int tc_polyfit_setup(const int dim[3], const tc_vec3 *pts, int degree, tc_polyfit *out_fit);
/* Setup + least squares over the grid points; vals[i*7 + comp]. */
int tc_polyfit_build(const int dim[3], const tc_vec3 *pts, const double *vals, int degree, tc_polyfit *out_fit);
/* Design-matrix row at p (nterms values). */
void tc_polyfit_row(const tc_polyfit *fit, tc_vec3 p, double *out_row);
void tc_polyfit_eval(const tc_polyfit *fit, tc_vec3 p, double out[TC_POLY_NCOMP]);

#endif
