/* bake — the level-3 model sampled on an n-times finer parameter lattice and stored as a
 * tetrahedral mesh (Borst's future work: near-spline accuracy at level-2 cost). Lattice
 * point u = (i/n, j/n, k/n) gets position s(u) (the forward spline in tracked space), error
 * vector cpos(u) - s(u) and error quaternion cq(u) (renormalized); tc_tetmesh_build then
 * makes the mesh with the fine lattice as its grid and a shell of the coarse mesh's
 * thickness (shell_scale * n fine cells). At the coarse nodes the mesh carries the grid's
 * own corrections exactly (the splines interpolate there).
 */
#ifndef TC_BAKE_H
#define TC_BAKE_H

#include "core/spline.h"
#include "core/tetmesh.h"

#define TC_BAKE_MAX 16
/* Most vertices a baked mesh may have (the builder and the blob loader both hold to it). */
#define TC_BAKE_MAX_POINTS 4000000

/* Fine lattice dims for a coarse grid and factor n. */
void tc_bake_dims(const int dim[3], int n, int out_fine[3]);
/* Build the baked mesh (parity 0). Allocates; TC_OK, TC_ERR_ARG, TC_ERR_GRID, TC_ERR_NOMEM. */
int tc_bake_build(const tc_tricubic *fwd, const tc_tricubic *cpos, const tc_tricubic *cq, int has_ori, int n,
                  int shell, double shell_scale, tc_tetmesh *out_mesh);

#endif
