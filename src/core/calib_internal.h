/* calib_internal — the tc_calib object, shared by the pipeline (calib.c) and the blob
 * serializer (blob.c). Nothing outside src/core includes this. */
#ifndef TC_CALIB_INTERNAL_H
#define TC_CALIB_INTERNAL_H

#include "core/lut.h"
#include "core/polyfit.h"
#include "core/rbf.h"
#include "core/rigid.h"
#include "core/spline.h"
#include "core/tetmesh.h"
#include "trackcal/calib.h"

struct tc_calib {
    tc_build_options opt;
    int dim[3];
    int npts;
    int has_ori;
    tc_quat q_correct;
    tc_rigid rigid;          /* level 1 */

    /* Grid after level 1, per point (index i + l*(j + m*k)). */
    tc_vec3 *correct;
    tc_vec3 *tracked;        /* level-1 transformed tracked positions */
    tc_vec3 *err;            /* eq. 2 */
    tc_quat *qerr;           /* eq. 3, sign-aligned to one another (identity without orientation) */

    /* Level 2: one or two tetrahedrizations. */
    int nmesh;
    tc_tetmesh mesh[2];

    /* Level 3. */
    tc_tricubic fwd;         /* s(u,v,w): tracked positions (3) */
    tc_tricubic cpos;        /* correct positions (3) */
    tc_tricubic cq;          /* error quaternions (4) */
    double T[12];            /* real -> parameter space: u = T[0..8] p + T[9..11] */
    double Tinv[12];         /* parameter -> real space */
    double cell;             /* mean cell edge in tracked space, for tolerances */

    /* Extra models (calib.h enum tc_model); models = TC_MODEL_BIT mask of those present. */
    unsigned models;
    int default_model;
    char select_reason[256];
    tc_rbf rbf[2];           /* [TC_RBF_MQ], [TC_RBF_TPS]; centres = tracked */
    tc_polyfit poly;
    tc_lut lut;
    tc_tetmesh baked;        /* fine lattice mesh, parity 0 */
    int bake_n;

    tc_build_report report;
    uint32_t id;             /* CRC-32 of the blob this came from (0 = never saved) */
};

/* Pipeline helpers used by the blob loader after it filled the arrays. */
int tc_calib_finish(tc_calib *cal);
/* The 7 correction components per grid point (error vector, error quaternion) the RBF and
 * polynomial models fit; malloc'd, caller frees. */
double *tc_calib_model_values(const tc_calib *cal);

#endif
