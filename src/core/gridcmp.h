/* gridcmp — differences between two measurements of the same grid (Borst Table 1): position
 * difference = length of the difference of the tracked positions, angle difference = shortest
 * rotation between the tracked orientations. Pure. */
#ifndef TC_GRIDCMP_H
#define TC_GRIDCMP_H

#include "core/stats.h"
#include "trackcal/calib.h"

typedef struct {
    int n;                 /* points compared */
    int has_angle;         /* both grids have orientations */
    tc_stats pos;          /* of |p1 - p2| */
    tc_stats angle_deg;    /* of angle(q1, q2), degrees */
    double max_correct_diff; /* largest |correct1 - correct2|: nonzero = not the same grid */
} tc_gridcmp;

/* n points of two grids, point v of one matching point v of the other. q1/q2 may be NULL
 * (no angle statistics). scratch must hold 2n doubles. TC_OK or TC_ERR_ARG (n < 1). */
int tc_gridcmp_compute(int n, const tc_vec3 *correct1, const tc_vec3 *tracked1, const tc_quat *q1,
                       const tc_vec3 *correct2, const tc_vec3 *tracked2, const tc_quat *q2,
                       double *scratch, tc_gridcmp *out_cmp);

#endif
