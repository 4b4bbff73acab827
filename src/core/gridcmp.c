/* gridcmp — repeated-grid statistics. */
#include "core/gridcmp.h"

#include "core/tcmath.h"

#include <string.h>

int tc_gridcmp_compute(int n, const tc_vec3 *c1, const tc_vec3 *t1, const tc_quat *q1,
                       const tc_vec3 *c2, const tc_vec3 *t2, const tc_quat *q2, double *scratch,
                       tc_gridcmp *out)
{
    memset(out, 0, sizeof *out);
    if (n < 1 || !c1 || !t1 || !c2 || !t2 || !scratch)
        return TC_ERR_ARG;
    double *dp = scratch, *da = scratch + n;
    out->n = n;
    out->has_angle = q1 && q2;
    for (int v = 0; v < n; v++) {
        dp[v] = tc_v3_norm(tc_v3_sub(t1[v], t2[v]));
        double dc = tc_v3_norm(tc_v3_sub(c1[v], c2[v]));
        if (dc > out->max_correct_diff)
            out->max_correct_diff = dc;
        if (out->has_angle)
            da[v] = tc_q_angle_between(q1[v], q2[v]) * 180.0 / M_PI;
    }
    tc_stats_compute(dp, n, &out->pos);
    if (out->has_angle)
        tc_stats_compute(da, n, &out->angle_deg);
    return TC_OK;
}
