/* bake — sample the level-3 model onto a fine tetrahedral mesh. */
#include "core/bake.h"

#include "core/tcmath.h"

#include <stdlib.h>

void tc_bake_dims(const int dim[3], int n, int fine[3])
{
    for (int a = 0; a < 3; a++)
        fine[a] = (dim[a] - 1) * n + 1;
}

int tc_bake_build(const tc_tricubic *fwd, const tc_tricubic *cpos, const tc_tricubic *cq, int has_ori, int n,
                  int shell, double shell_scale, tc_tetmesh *out)
{
    if (!fwd || !cpos || !cq || !out || n < 1 || n > TC_BAKE_MAX || !(shell_scale > 0))
        return TC_ERR_ARG;
    int fd[3];
    tc_bake_dims(fwd->dim, n, fd);
    long nv = (long)fd[0] * fd[1] * fd[2];
    if (nv > TC_BAKE_MAX_POINTS)
        return TC_ERR_ARG;
    tc_vec3 *pos = malloc((size_t)nv * sizeof *pos), *err = malloc((size_t)nv * sizeof *err);
    tc_quat *qe = malloc((size_t)nv * sizeof *qe);
    int rc = TC_ERR_NOMEM;
    if (!pos || !err || !qe)
        goto out;
    for (int k = 0; k < fd[2]; k++)
        for (int j = 0; j < fd[1]; j++)
            for (int i = 0; i < fd[0]; i++) {
                long v = i + (long)fd[0] * (j + (long)fd[1] * k);
                double u[3] = {(double)i / n, (double)j / n, (double)k / n}, s[3], cp[3], q[4];
                tc_tricubic_eval(fwd, u, s, NULL);
                tc_tricubic_eval(cpos, u, cp, NULL);
                pos[v] = tc_v3(s[0], s[1], s[2]);
                err[v] = tc_v3(cp[0] - s[0], cp[1] - s[1], cp[2] - s[2]);
                if (has_ori) {
                    tc_tricubic_eval(cq, u, q, NULL);
                    qe[v] = tc_q_normalize(tc_q(q[0], q[1], q[2], q[3]));
                } else {
                    qe[v] = tc_q_identity();
                }
            }
    rc = tc_tetmesh_build(fd, pos, err, qe, 0, shell, shell_scale * n, out);
out:
    free(pos);
    free(err);
    free(qe);
    return rc;
}
