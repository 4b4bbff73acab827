/*
 * trackcal/calib.h — build, serialize, load and apply an EM tracker calibration.
 *
 * The three levels of Borst's tracker calibration:
 *   level 1  error-minimizing rigid-body transform (Section 2.1)
 *   level 2  barycentric interpolation of error vectors / error quaternions over a
 *            tetrahedral mesh of the warped grid, with a transition shell (2.2)
 *   level 3  inverse of a tricubic spline model of the warp, corrections
 *            interpolated in the spline's parameter space (2.3)
 *
 * The library is pure: no I/O, no globals, no clocks. tc_calib_apply() does not
 * allocate and is safe to call from several threads on one calibration.
 * Every function that can fail returns a tc_status (0 = TC_OK, negative = error).
 *
 * Conventions: positions in the grid file's units (usually inches); quaternions
 * w-first, unit, rotating sensor-frame vectors into the base frame.
 */
#ifndef TRACKCAL_CALIB_H
#define TRACKCAL_CALIB_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef struct { double x, y, z; } tc_vec3;
typedef struct { double w, x, y, z; } tc_quat;
typedef struct { tc_vec3 p; tc_quat q; } tc_pose;

typedef enum {
    TC_OK = 0,
    TC_ERR_ARG = -1,       /* bad argument (our caller's bug) */
    TC_ERR_NOMEM = -2,
    TC_ERR_GRID = -3,      /* grid data unusable (too small, degenerate, non-finite) */
    TC_ERR_FORMAT = -4,    /* blob malformed: truncated, bad sizes, bad values */
    TC_ERR_CHECKSUM = -5,
    TC_ERR_VERSION = -6,   /* blob magic right, format version unsupported */
    TC_ERR_NUMERIC = -7,   /* a linear-algebra routine failed */
    TC_ERR_MAGIC = -8      /* not a trackcal blob */
} tc_status;

const char *tc_strerror(int status);

/* Where a sample fell. */
typedef enum {
    TC_REGION_GRID = 0,    /* inside the measured grid: full correction */
    TC_REGION_SHELL = 1,   /* in the transition shell: correction fades to zero */
    TC_REGION_OUTSIDE = 2  /* beyond the shell: only level 1 is applied */
} tc_region;

/* Result flags. */
enum {
    TC_FLAG_NOT_CONVERGED = 1u << 0, /* level-3 inverse hit its step cap; level-2 value used */
    TC_FLAG_FOLDED = 1u << 1,        /* sample lies in a folded (inverted) cell */
    TC_FLAG_FALLBACK = 1u << 2,      /* level 3 requested, level 2 applied (shell, no root) */
    TC_FLAG_NO_ORIENTATION = 1u << 3 /* calibration has no orientation data: q passed through level 1 */
};

enum tc_rigid_method { TC_RIGID_SVD = 0, TC_RIGID_SIMPLEX = 1 };
enum tc_tets { TC_TETS_A = 1, TC_TETS_B = 2, TC_TETS_AVERAGE = 3 };
enum tc_spline_end { TC_END_NOT_A_KNOT = 0, TC_END_NATURAL = 1 };
enum tc_solver { TC_SOLVER_NEWTON = 0, TC_SOLVER_SIMPLEX = 1 };
/* Level-3 position correction at the found (u,v,w). */
enum tc_pos_interp {
    TC_POS_SPLINE = 0,        /* tricubic interpolant of the correct grid positions (default) */
    TC_POS_AFFINE = 1,        /* the paper's T^-1(u,v,w) */
    TC_POS_TRILINEAR_ERR = 2  /* the paper's trilinear interpolation of error vectors */
};
/* Level-3 orientation correction at the found (u,v,w). */
enum tc_ori_interp { TC_ORI_TRICUBIC = 0, TC_ORI_TRILINEAR = 1 };

/* Correction models after level 1. Every model corrects the level-1 transformed pose; the
 * paper's levels are TC_MODEL_LEVELS. The others are applied where level 2's mesh says the
 * sample is inside the grid; in the shell they give level 2's fading correction (flag
 * TC_FLAG_FALLBACK), beyond it level 1 only. TC_MODEL_BAKED carries its own mesh and shell. */
enum tc_model {
    TC_MODEL_DEFAULT = 0,  /* tc_apply_options only: the calibration's selected model */
    TC_MODEL_LEVELS = 1,   /* levels 2 and 3 of the paper (level chosen by .level) */
    TC_MODEL_RBF_MQ = 2,   /* Hardy multiquadric RBF + linear term, exact at the grid points */
    TC_MODEL_RBF_TPS = 3,  /* polyharmonic r^3 RBF + linear term, exact at the grid points */
    TC_MODEL_POLY = 4,     /* least-squares polynomial in tracked coordinates (baseline) */
    TC_MODEL_LUT = 5,      /* regular tracked-space lattice, trilinear lookup (baseline) */
    TC_MODEL_CURVGRID = 6, /* trilinear curvilinear grid, Newton point location (baseline) */
    TC_MODEL_BAKED = 7     /* level 3 sampled onto a finer tetrahedral mesh */
};
#define TC_MODEL_COUNT 8
#define TC_MODEL_BIT(m) (1u << (m))
#define TC_MODELS_ALL 0xFEu /* every model but TC_MODEL_DEFAULT */
/* "levels", "rbf-mq", "rbf-tps", "poly", "lut", "curvgrid", "baked"; NULL if out of range
 * ("default" for 0). tc_model_parse returns the model or -1. */
const char *tc_model_name(int model);
int tc_model_parse(const char *name);

/* Grid measurements: dim[0] x dim[1] x dim[2] points, index i + l*(j + m*k). */
typedef struct {
    int dim[3];
    const tc_vec3 *correct;   /* correct positions, user frame */
    const tc_vec3 *tracked;   /* tracked (reported) positions */
    const tc_quat *q_tracked; /* tracked orientations, or NULL for position only */
    tc_quat q_correct;        /* the constant true sensor orientation (Section 2.4) */
} tc_grid;

typedef struct {
    int rigid_method;       /* enum tc_rigid_method */
    int tets;               /* enum tc_tets */
    int shell;              /* build the transition shell (1) or not (0) */
    double shell_scale;     /* shell thickness in cells (projection factor), > 0 */
    int spline_end;         /* enum tc_spline_end */
    int solver;             /* default level-3 solver, enum tc_solver */
    int max_steps;          /* default level-3 step cap (0 = the solver's default) */
    int pos_interp;         /* enum tc_pos_interp */
    int ori_interp;         /* enum tc_ori_interp */
    /* Extra models (0 everywhere = the paper's levels only, as before). */
    unsigned models;        /* TC_MODEL_BIT() mask; TC_MODEL_LEVELS is always built */
    int poly_degree;        /* 2..4, 0 = 3 */
    int bake;               /* baked lattice refinement 1..16, 0 = TC_BAKE_DEFAULT */
    double rbf_shape;       /* multiquadric c in cells, 0 = choose by plane hold-out */
    int lut_refine;         /* LUT lattice points per grid cell edge 1..8, 0 = 2 */
} tc_build_options;

#define TC_BAKE_DEFAULT 3

void tc_build_options_default(tc_build_options *out_opt);

#define TC_REPORT_MAX_FOLDS 64

/* What the build found, for the operator. */
typedef struct {
    double rigid_rms;        /* level-1 residual, RMS over grid points */
    double rigid_max;        /* largest level-1 residual */
    int ntets;               /* tetrahedra per tetrahedrization (shell included) */
    int nfolded;             /* grid cells with an inverted tetrahedron or a Jacobian sign change */
    int folded_cells[TC_REPORT_MAX_FOLDS][3]; /* the first folded cells, (i,j,k) */
} tc_build_report;

typedef struct tc_calib tc_calib;

/* Build every level from grid measurements. out_report may be NULL. */
int tc_calib_build(const tc_grid *grid, const tc_build_options *opt, tc_calib **out_calib,
                   tc_build_report *out_report);
void tc_calib_destroy(tc_calib *calib);

/* Per-call choices; tc_apply_options_default() takes them from the calibration. */
typedef struct {
    int level;      /* 0 (pass through) .. 3 */
    int solver;     /* enum tc_solver */
    int max_steps;  /* step cap of the level-3 inverse, > 0 */
    int model;      /* enum tc_model; 0 (zeroed struct) = the calibration's selected model.
                       For a model other than TC_MODEL_LEVELS, level 0 and 1 mean what they
                       always do and level 2 or 3 apply the model (result level 3; 2 with
                       TC_FLAG_FALLBACK in the shell). */
} tc_apply_options;

void tc_apply_options_default(const tc_calib *calib, tc_apply_options *out_opt);

typedef struct {
    tc_pose pose;        /* corrected pose */
    uint8_t level;       /* level actually applied */
    uint8_t region;      /* tc_region */
    uint16_t flags;      /* TC_FLAG_* */
    uint16_t steps;      /* level-3 inverse steps taken */
    double uvw[3];       /* level-3 parameter-space position (when level 3 applied) */
    double residual;     /* level-3 |s(u,v,w) - p| */
} tc_result;

/* Correct one sample. No allocation; returns TC_OK or TC_ERR_ARG. */
int tc_calib_apply(const tc_calib *calib, const tc_apply_options *opt, const tc_pose *in,
                   tc_result *out_result);

/* Introspection. */
void tc_calib_dims(const tc_calib *calib, int out_dim[3]);
int tc_calib_has_orientation(const tc_calib *calib);
const tc_build_options *tc_calib_options(const tc_calib *calib);
/* The level-1 transform: p1 = R p + t, q1 = qR q. */
void tc_calib_rigid(const tc_calib *calib, double out_R[9], tc_vec3 *out_t, tc_quat *out_qR);

/* Models built into a calibration (TC_MODEL_BIT mask, TC_MODEL_LEVELS always set). */
unsigned tc_calib_models(const tc_calib *calib);
/* The model tc_calib_apply uses for TC_MODEL_DEFAULT (TC_MODEL_LEVELS unless selected). */
int tc_calib_default_model(const tc_calib *calib);
/* Store the default model and a one-line reason (kept in the blob, shown by --info).
 * TC_ERR_ARG if the model is not built. */
int tc_calib_select_model(tc_calib *calib, int model, const char *reason);
const char *tc_calib_select_reason(const tc_calib *calib); /* "" if never selected */

/* Parameters the build chose, for reports. */
typedef struct {
    double rbf_shape;        /* multiquadric c, cells */
    double rbf_scale;        /* the cell: RBF distances are divided by it */
    double rbf_score;        /* its plane hold-out RMS error vector residual */
    int rbf_centres;         /* kernel evaluations per sample */
    int poly_degree, poly_terms;
    int lut_dim[3];
    int bake, bake_dim[3], bake_tets;
} tc_model_info;
void tc_calib_model_info(const tc_calib *calib, tc_model_info *out_info);

/* Grid data after level 1 (index i + l*(j + m*k), tc_calib_dims points): correct positions,
 * level-1 transformed tracked positions, error vectors. */
void tc_calib_grid_data(const tc_calib *calib, const tc_vec3 **out_correct, const tc_vec3 **out_tracked,
                        const tc_vec3 **out_err);
/* Level 2's first mesh: extended vertex lattice dims and vertices (shell included). */
void tc_calib_mesh_vertices(const tc_calib *calib, int out_dim[3], const tc_vec3 **out_vert);
/* Level 3's forward spline s(u,v,w) in tracked space. */
tc_vec3 tc_calib_spline_point(const tc_calib *calib, const double uvw[3]);

/* Provenance stored in a blob. */
typedef struct {
    uint64_t source_hash;    /* FNV-1a 64 of the grid file bytes */
    int64_t build_time;      /* seconds since the Unix epoch */
    char source_name[128];   /* NUL-terminated grid file name */
    char units[16];          /* e.g. "in", "mm" */
} tc_provenance;

/* Serialize to a malloc'd buffer (free() it). Explicit little-endian, CRC-32 trailer. */
int tc_calib_save(const tc_calib *calib, const tc_provenance *prov, uint8_t **out_buf,
                  size_t *out_len);
/* Parse and validate a blob (hostile bytes welcome). On failure err gets one line. */
int tc_calib_load(const uint8_t *buf, size_t len, tc_calib **out_calib,
                  tc_provenance *out_prov, char *err, size_t errlen);
/* The calibration's identity: CRC-32 of its blob, as written. */
uint32_t tc_calib_id(const tc_calib *calib);

#ifdef __cplusplus
}
#endif
#endif
