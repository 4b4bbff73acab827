/* tetmesh — level 2 (Borst Section 2.2): a tetrahedral mesh of the warped grid with a
 * transition shell, a voxel index and per-tet barycentric inverses, interpolating error
 * vectors and error quaternions.
 *
 * Vertex lattice: the grid's l x m x n points, grown by one layer on every side when the
 * shell is on (ext dims l+2, m+2, n+2). Vertex (i,j,k) of the extended lattice has index
 * i + L*(j + M*k) with L, M the extended dims. Cells are split into 5 tetrahedra with a
 * parity that alternates from cell to cell so shared faces agree.
 */
#ifndef TC_TETMESH_H
#define TC_TETMESH_H

#include "trackcal/calib.h"
#include <stdint.h>

/* Per-tet flags. */
enum { TC_TET_SHELL = 1u << 0, TC_TET_INVERTED = 1u << 1 };

typedef struct {
    int dim[3];          /* extended vertex lattice dims */
    int shell;           /* 1 if the outer layer is a shell */
    int parity;          /* 0 = tetrahedrization A, 1 = B */
    int nverts;
    tc_vec3 *vert;       /* tracked-space positions (level-1 transformed), shell included */
    tc_vec3 *err;        /* error vectors, zero on shell vertices */
    tc_quat *qerr;       /* error quaternions (sign-aligned to one another), identity on shell */
    int ntets;
    int32_t (*tet)[4];   /* vertex indices */
    double (*bary)[12];  /* barycentric map: (w1,w2,w3) = M (p - v0), M row-major [0..8], v0 [9..11] */
    uint8_t *tflags;     /* TC_TET_* */
    int32_t *tcell;      /* cell index (in the extended lattice) of each tet */
    /* Voxel index over the bounding box of all tets. */
    double vlo[3];       /* box origin */
    double vinv[3];      /* voxels per unit length per axis */
    int vdim[3];
    int32_t *voff;       /* nvox + 1 offsets into vtet */
    int32_t *vtet;       /* tet indices, ascending within each voxel */
    int nvtet;
} tc_tetmesh;

/* Build from grid data already transformed by level 1. dim = grid dims (>= 2 each),
 * tracked/err/qerr are per grid point (index i + l*(j + m*k)); qerr may be NULL (then
 * identity). shell_scale: shell thickness in cells. Allocates; tc_tetmesh_fini frees. */
int tc_tetmesh_build(const int dim[3], const tc_vec3 *tracked, const tc_vec3 *err,
                     const tc_quat *qerr, int parity, int shell, double shell_scale,
                     tc_tetmesh *out_mesh);
void tc_tetmesh_fini(tc_tetmesh *mesh);

/* Tet containing p (barycentric weights >= -tol), or -1. Deterministic: among several
 * containing tets (folded mesh), the lowest-index non-inverted one, else the lowest.
 * out_w gets the 4 weights. No allocation. */
int tc_tetmesh_locate(const tc_tetmesh *mesh, tc_vec3 p, double tol, double out_w[4]);

/* Correction at p (eq. 6): returns the tet index or -1 (outside: dp = 0, dq = identity).
 * out_region: TC_REGION_GRID / SHELL / OUTSIDE; out_folded: tet is inverted. */
int tc_tetmesh_correct(const tc_tetmesh *mesh, tc_vec3 p, tc_vec3 *out_dp, tc_quat *out_dq,
                       int *out_region, int *out_folded);

/* Number of grid cells (unextended indices) containing an inverted tet; writes up to max
 * (i,j,k) triples. */
int tc_tetmesh_folded_cells(const tc_tetmesh *mesh, int (*out_cells)[3], int max);

/* Rebuild the voxel index from vert/tet (used after loading a blob, and by build). */
int tc_tetmesh_index(tc_tetmesh *mesh);

#define TC_TET_TOL 1e-9

#endif
