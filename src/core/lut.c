/* lut — regular tracked-space lattice with trilinear lookup. */
#include "core/lut.h"

#include "core/spline.h"
#include "core/tcmath.h"

#include <stdlib.h>
#include <string.h>

int tc_lut_init(const int dim[3], const double lo[3], const double step[3], tc_lut *l)
{
    if (!dim || !lo || !step || !l)
        return TC_ERR_ARG;
    memset(l, 0, sizeof *l);
    long n = 1;
    for (int a = 0; a < 3; a++) {
        if (dim[a] < 2 || dim[a] > 1000 || !isfinite(lo[a]) || !(step[a] > 0) || !isfinite(step[a]))
            return TC_ERR_ARG;
        n *= dim[a];
    }
    if (n > TC_LUT_MAX_POINTS)
        return TC_ERR_ARG;
    l->val = calloc((size_t)n * TC_LUT_NCOMP, sizeof *l->val);
    if (!l->val)
        return TC_ERR_NOMEM;
    memcpy(l->dim, dim, sizeof l->dim);
    memcpy(l->lo, lo, sizeof l->lo);
    memcpy(l->step, step, sizeof l->step);
    return TC_OK;
}

void tc_lut_fini(tc_lut *l)
{
    if (!l)
        return;
    free(l->val);
    memset(l, 0, sizeof *l);
}

tc_vec3 tc_lut_point(const tc_lut *l, int i, int j, int k)
{
    return tc_v3(l->lo[0] + i * l->step[0], l->lo[1] + j * l->step[1], l->lo[2] + k * l->step[2]);
}

int tc_lut_eval(const tc_lut *l, tc_vec3 p, double out[TC_LUT_NCOMP])
{
    const double x[3] = {p.x, p.y, p.z};
    double u[3];
    for (int a = 0; a < 3; a++) {
        u[a] = (x[a] - l->lo[a]) / l->step[a];
        /* A hair of slack so the box's own faces (and rounding on them) are inside. */
        if (!(u[a] >= -1e-9 && u[a] <= l->dim[a] - 1 + 1e-9))
            return -1;
    }
    tc_trilinear_eval(l->dim, TC_LUT_NCOMP, l->val, u, out);
    return 0;
}
