/* rigid — level 1 (Borst Section 2.1): the rigid-body transform p' = R p + t minimizing
 * sum |p_correct - (R p_tracked + t)|^2 (eq. 1). Closed form by SVD (reflection-safe), or
 * the paper's downhill simplex over Euler angles with the centroid translations. */
#ifndef TC_RIGID_H
#define TC_RIGID_H

#include "trackcal/calib.h"

typedef struct {
    double R[9];    /* rotation, row-major */
    tc_vec3 t;      /* translation */
    tc_quat q;      /* R as a quaternion (w >= 0) */
} tc_rigid;

/* method: TC_RIGID_SVD or TC_RIGID_SIMPLEX. n >= 3 non-collinear points. */
int tc_rigid_fit(int n, const tc_vec3 *tracked, const tc_vec3 *correct, int method,
                 tc_rigid *out_rigid);
tc_vec3 tc_rigid_apply_p(const tc_rigid *rb, tc_vec3 p);
tc_quat tc_rigid_apply_q(const tc_rigid *rb, tc_quat q);
/* Residuals |correct - T tracked|: RMS and max. */
void tc_rigid_residuals(const tc_rigid *rb, int n, const tc_vec3 *tracked, const tc_vec3 *correct,
                        double *out_rms, double *out_max);

/* Section 2.4: q_correct from the tracked orientations (already in {F}) of the unrotated
 * sensor q0, the sensor rotated by a positive angle about a (q1) and about b (q2). */
int tc_qcorrect(tc_vec3 a, tc_vec3 b, tc_quat q0, tc_quat q1, tc_quat q2, tc_quat *out_q);

#endif
