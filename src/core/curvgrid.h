/* curvgrid — the grid as a curvilinear trilinear mesh (a baseline): each cell maps the unit
 * cube trilinearly onto its 8 tracked corners; a sample is located by Newton's method on
 * that piecewise map (the cell is re-chosen from the current estimate every step), and the
 * corrections are interpolated trilinearly at the found lattice coordinates. Exact at nodes.
 */
#ifndef TC_CURVGRID_H
#define TC_CURVGRID_H

#include "trackcal/calib.h"

#define TC_CURVGRID_STEPS 30

/* Find u with X(u) = p, X the piecewise trilinear map of nodes (grid index i + l*(j + m*k)),
 * starting at u0 (clamped to the box). Returns steps taken (>= 0) when |X(u) - p| <= tol,
 * -1 when not converged or outside the box by more than margin cells. No allocation. */
int tc_curvgrid_locate(const int dim[3], const tc_vec3 *nodes, tc_vec3 p, const double u0[3], double tol,
                       double margin, double out_u[3]);

#endif
