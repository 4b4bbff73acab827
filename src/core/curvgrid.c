/* curvgrid — Newton point location in a trilinear curvilinear grid. */
#include "core/curvgrid.h"

#include "core/tcmath.h"

static void trilinear_map(const int dim[3], const tc_vec3 *nodes, const double u[3], tc_vec3 *X, double J[9])
{
    int c[3];
    double t[3];
    for (int a = 0; a < 3; a++) {
        double x = fmin(fmax(u[a], 0.0), dim[a] - 1.0);
        c[a] = (int)floor(x);
        if (c[a] > dim[a] - 2)
            c[a] = dim[a] - 2;
        t[a] = u[a] - c[a]; /* not clamped: the edge cells extrapolate */
    }
    const int sj = dim[0], sk = dim[0] * dim[1];
    const int base = c[0] + sj * c[1] + sk * c[2];
    tc_vec3 x = {0, 0, 0}, du[3] = {{0, 0, 0}, {0, 0, 0}, {0, 0, 0}};
    for (int corner = 0; corner < 8; corner++) {
        int di = corner & 1, dj = (corner >> 1) & 1, dk = (corner >> 2) & 1;
        double wi = di ? t[0] : 1 - t[0], wj = dj ? t[1] : 1 - t[1], wk = dk ? t[2] : 1 - t[2];
        double si = di ? 1 : -1, sjg = dj ? 1 : -1, skg = dk ? 1 : -1;
        tc_vec3 v = nodes[base + di + sj * dj + sk * dk];
        x = tc_v3_add(x, tc_v3_scale(v, wi * wj * wk));
        du[0] = tc_v3_add(du[0], tc_v3_scale(v, si * wj * wk));
        du[1] = tc_v3_add(du[1], tc_v3_scale(v, wi * sjg * wk));
        du[2] = tc_v3_add(du[2], tc_v3_scale(v, wi * wj * skg));
    }
    *X = x;
    for (int a = 0; a < 3; a++) {
        J[0 + a] = du[a].x;
        J[3 + a] = du[a].y;
        J[6 + a] = du[a].z;
    }
}

int tc_curvgrid_locate(const int dim[3], const tc_vec3 *nodes, tc_vec3 p, const double u0[3], double tol,
                       double margin, double out_u[3])
{
    double u[3];
    for (int a = 0; a < 3; a++)
        u[a] = fmin(fmax(u0[a], 0.0), dim[a] - 1.0);
    for (int step = 0; step <= TC_CURVGRID_STEPS; step++) {
        tc_vec3 X;
        double J[9], Ji[9];
        trilinear_map(dim, nodes, u, &X, J);
        tc_vec3 r = tc_v3_sub(p, X);
        if (tc_v3_norm(r) <= tol) {
            for (int a = 0; a < 3; a++) {
                if (u[a] < -margin || u[a] > dim[a] - 1 + margin)
                    return -1;
                out_u[a] = u[a];
            }
            return step;
        }
        if (tc_m3_inverse(J, Ji) != 0)
            return -1;
        tc_vec3 d = tc_m3_apply(Ji, r);
        const double dd[3] = {d.x, d.y, d.z};
        for (int a = 0; a < 3; a++) {
            /* Damp to one cell per step so a jump cannot leave the grid for good. */
            double s = fmin(fmax(dd[a], -1.0), 1.0);
            u[a] = fmin(fmax(u[a] + s, -margin - 1), dim[a] - 1 + margin + 1);
        }
    }
    return -1;
}
