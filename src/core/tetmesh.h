/* tetmesh — level 2 (Borst Section 2.2): a tetrahedral mesh of the warped grid with a
 * transition shell, a voxel index and per-tet barycentric inverses, interpolating error
 * vectors and error quaternions.
 *
 * Vertex lattice: the grid's l x m x n points, grown by one layer on every side when the
 * shell is on (ext dims l+2, m+2, n+2). Vertex (i,j,k) of the extended lattice has index
 * i + L*(j + M*k) with L, M the extended dims. Cells are split into 5 tetrahedra with a
 * parity that alternates from cell to cell so shared faces agree.
 *
 * Cell split: with (i,j,k) the cell's grid (unextended) index, s = (i+j+k+parity) & 1.
 * s = 0 puts the central tet on the odd corners {100,010,001,111} (corner bits dx,dy,dz),
 * s = 1 on the even corners {000,110,101,011}; the four others are each remaining corner
 * with its three edge neighbours. Shell cells continue the same alternation, so the inner
 * tets are the same with or without the shell. Tets are stored cell by cell (cell index
 * ascending, 5 per cell), vertices ordered so the ideal (regular lattice) volume is positive.
 *
 * Orientation: sigma = sign of the total signed volume of the inner tets on the correct
 * positions (tracked + err), which form a regular lattice. A tet whose tracked signed volume
 * has the sign opposite to sigma is inverted (the warp folded its cell); one whose 3x3 edge
 * matrix is not invertible (tc_m3_inverse fails) is degenerate and never found by a lookup.
 */
#ifndef TC_TETMESH_H
#define TC_TETMESH_H

#include "trackcal/calib.h"
#include <stdint.h>

/* Per-tet flags. */
/* TC_TET_NEARFOLD: the tet's cell has an inverted tet, or the tet's box overlaps an inverted
 * tet's box. Lookups prefer non-inverted tets, and inside a fold every point of an inverted
 * tet is also inside positive ones: this bit is what lets those samples be flagged. */
enum {
    TC_TET_SHELL = 1u << 0,
    TC_TET_INVERTED = 1u << 1,
    TC_TET_DEGENERATE = 1u << 2,
    TC_TET_NEARFOLD = 1u << 3
};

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
    /* Voxel index over the bounding box of all tets (about one voxel per tet). A voxel
     * lists each tet whose bounding box, padded by TC_TET_PAD of its size, overlaps it,
     * unless the whole voxel lies beyond one of the tet's face planes (a barycentric
     * weight < -TC_TET_PAD all over it). Degenerate tets are not listed. */
    double vlo[3];       /* box origin */
    double vinv[3];      /* voxels per unit length per axis */
    int vdim[3];
    int32_t *voff;       /* nvox + 1 offsets into vtet */
    int32_t *vtet;       /* tet indices, ascending within each voxel */
    int nvtet;
} tc_tetmesh;

/* Build from grid data already transformed by level 1. dim = grid dims (>= 2 each),
 * tracked/err/qerr are per grid point (index i + l*(j + m*k)); qerr may be NULL (then
 * identity). shell_scale: shell thickness in cells (> 0, used when shell = 1).
 * Returns TC_OK, TC_ERR_ARG (NULL pointers, bad parity/shell_scale), TC_ERR_GRID (dims,
 * non-finite data, no usable tet) or TC_ERR_NOMEM. Allocates; tc_tetmesh_fini frees
 * (also safe on a zeroed or failed mesh). */
int tc_tetmesh_build(const int dim[3], const tc_vec3 *tracked, const tc_vec3 *err,
                     const tc_quat *qerr, int parity, int shell, double shell_scale,
                     tc_tetmesh *out_mesh);
void tc_tetmesh_fini(tc_tetmesh *mesh);

/* Rebuild a mesh from its vertex arrays alone (all a blob needs to store): ext_dim =
 * mesh->dim, shell, parity, and nverts = product(ext_dim) entries of vert/err/qerr as built.
 * Derives tets, barycentric maps, flags and the index exactly as tc_tetmesh_build did, so
 * no derived array has to be trusted from a file. Copies the inputs. Returns TC_OK,
 * TC_ERR_ARG, TC_ERR_GRID (dims, non-finite values, no usable tet) or TC_ERR_NOMEM. */
int tc_tetmesh_from_vertices(const int ext_dim[3], int shell, int parity, const tc_vec3 *vert,
                             const tc_vec3 *err, const tc_quat *qerr, tc_tetmesh *out_mesh);

/* Tet containing p (barycentric weights >= -tol), or -1. Deterministic: among several
 * containing tets (folded mesh, or p on a shared face), non-inverted before inverted, grid
 * before shell, then the lowest index. Gives the same answer as a linear search over all tets for
 * 0 <= tol <= TC_TET_PAD / 4 (the index pads tet boxes and face planes by TC_TET_PAD; see
 * voff). out_w gets the 4 weights. No allocation. */
int tc_tetmesh_locate(const tc_tetmesh *mesh, tc_vec3 p, double tol, double out_w[4]);

/* Correction at p (eq. 6), located with TC_TET_TOL: returns the tet index or -1 (outside:
 * dp = 0, dq = identity). out_region: TC_REGION_GRID / SHELL / OUTSIDE; out_folded: tet is
 * inverted or near a fold (TC_TET_NEARFOLD). out_region and out_folded may be NULL. No
 * allocation. */
int tc_tetmesh_correct(const tc_tetmesh *mesh, tc_vec3 p, tc_vec3 *out_dp, tc_quat *out_dq,
                       int *out_region, int *out_folded);

/* Number of grid cells (unextended indices, shell cells excluded) containing an inverted
 * tet; writes up to max (i,j,k) triples in ascending cell order. */
int tc_tetmesh_folded_cells(const tc_tetmesh *mesh, int (*out_cells)[3], int max);

/* Rebuild the voxel index from vert/tet/tflags (degenerate tets are left out); used after
 * loading a blob, and by build. Replaces any previous index. Returns TC_OK, TC_ERR_FORMAT
 * (a tet vertex index out of range, a non-finite vertex, no indexable tet) or TC_ERR_NOMEM. */
int tc_tetmesh_index(tc_tetmesh *mesh);

#define TC_TET_TOL 1e-9
#define TC_TET_PAD 1e-6

#endif
