/* lut — corrections resampled on a regular tracked-space lattice, looked up trilinearly
 * (a baseline: constant cost, no point location). The lattice spans the tracked grid's
 * bounding box; calib.c fills it from the level-3 model (level 2 where level 3 falls back,
 * zero correction outside the mesh). Components as rbf: 3 error vector + 4 error quaternion.
 */
#ifndef TC_LUT_H
#define TC_LUT_H

#include "trackcal/calib.h"

/* Most lattice points a LUT may have (the builder and the blob loader both hold to it). */
#define TC_LUT_MAX_POINTS 4000000
#define TC_LUT_NCOMP 7

typedef struct {
    int dim[3];     /* lattice points per axis (>= 2) */
    double lo[3];   /* lattice origin */
    double step[3]; /* spacing per axis (> 0) */
    double *val;    /* dim product * TC_LUT_NCOMP, index i + L*(j + M*k) */
} tc_lut;

/* Allocate a lattice (values zero). TC_OK, TC_ERR_ARG, TC_ERR_NOMEM. */
int tc_lut_init(const int dim[3], const double lo[3], const double step[3], tc_lut *out_lut);
void tc_lut_fini(tc_lut *lut);
/* Lattice point position. */
tc_vec3 tc_lut_point(const tc_lut *lut, int i, int j, int k);
/* Trilinear lookup; returns 0, or -1 (out untouched) if p is outside the lattice box. */
int tc_lut_eval(const tc_lut *lut, tc_vec3 p, double out[TC_LUT_NCOMP]);

#endif
