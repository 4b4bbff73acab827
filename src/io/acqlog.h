/* acqlog — the acquisition journal of tcal-acquire (OUT.partial) and the files made from it.
 * Pure: bytes in, records out; text out into caller buffers. No I/O here (see io/appendlog.h).
 *
 * The journal is a grid file of the engine's CSV dialect (io/csv.h) that grows by one line
 * per accepted point:
 *     # units: in
 *     # q_correct: w,x,y,z          (when known)
 *     # samples: N
 *     # grid: LxMxN                 (journal's box; required)
 *     # source: free text
 *     i,j,k,x_correct,y_correct,z_correct,x,y,z,qw,qx,qy,qz,n,sd_pos,sd_angle_deg
 * A later line for the same i,j,k supersedes an earlier one (a redo). A last line without
 * its newline is a torn append (the process died inside write()): it is dropped, and
 * valid_len says where the intact part ends. The complete grid (every box point once, i
 * fastest) is what tcal-build reads; it keeps the extra columns, which tcal-build ignores.
 * Numbers are kept exactly as read (quaternions only checked, not renormalized), so a point
 * formatted again is byte-identical to its journal line. */
#ifndef TC_ACQLOG_H
#define TC_ACQLOG_H

#include "trackcal/calib.h"

#include <stddef.h>

#define TC_ACQLOG_MAX_DIM 1000
#define TC_ACQLOG_MAX_POINTS 1000000

typedef struct {
    int dim[3];
    char units[16];
    int has_q_correct;
    tc_quat q_correct;
    int samples;         /* readings averaged per point, 0 = not stated */
    char source[160];    /* one line, no newline */
} tc_acqlog_meta;

typedef struct {
    int i, j, k;
    tc_vec3 correct;
    tc_pose tracked;
    int n;               /* readings averaged */
    double sd_pos;       /* RMS position spread of the readings */
    double sd_angle_deg; /* RMS angle spread, degrees */
    int line;            /* source line (parse), 0 otherwise */
} tc_acq_point;

typedef struct {
    tc_acqlog_meta meta;
    int npoints;          /* dim[0] * dim[1] * dim[2] */
    tc_acq_point *point;  /* [npoints], slot i + L (j + M k); valid where point[v].line > 0 */
    int present;          /* slots holding a point */
    int entries;          /* point lines read (redos included) */
    int superseded;       /* lines replaced by a later line for the same point */
    size_t valid_len;     /* bytes of the input up to and including the last complete line */
    int torn;             /* a partial last line was dropped */
    int torn_line;        /* its line number */
    int last_slot;        /* slot of the last line read, -1 = none */
} tc_acqlog;

static inline int tc_acqlog_slot(const int dim[3], int i, int j, int k)
{
    return i + dim[0] * (j + dim[1] * k);
}

/* Parse a journal. Returns 0, or -1 with "name:line: what was expected" in err. */
int tc_acqlog_parse(const char *text, size_t len, const char *name, tc_acqlog *out_log,
                    char *err, size_t errlen);
void tc_acqlog_fini(tc_acqlog *log);

/* Text of the header (metadata lines + column line). Returns the length, or -1 if cap is
 * too small. */
int tc_acqlog_format_header(const tc_acqlog_meta *meta, char *buf, size_t cap);
/* One point line with its newline; numbers %.17g (lossless). Length or -1. */
int tc_acqlog_format_point(const tc_acq_point *pt, char *buf, size_t cap);
/* The complete grid (header + every point in slot order) in a malloc'd NUL-terminated buffer. Returns 0,
 * or -1 with err naming the first missing point. */
int tc_acqlog_format_grid(const tc_acqlog *log, char **out_buf, size_t *out_len, char *err,
                          size_t errlen);

/* Set metadata "# key: value" in a CSV text: replaces the key's line among the lines before
 * the header, else inserts it just before the header. value must be one line. Result in a
 * malloc'd NUL-terminated buffer. Returns 0, or -1 (no header line, bad key/value, out of memory). */
int tc_acqlog_set_meta(const char *text, size_t len, const char *key, const char *value,
                       char **out_buf, size_t *out_len);

/* Planned grid points from a points file: CSV with columns i,j,k,x_correct,y_correct,z_correct
 * (each box point at most once; points of the box may be left out of the plan only if the
 * caller accepts an incomplete grid). out_plan gets dim and correct positions;
 * out_planned[slot] is 1 where the file has the point. Returns 0 or -1 with err. */
typedef struct {
    int dim[3];
    int npoints;
    tc_vec3 *correct;     /* [npoints] */
    unsigned char *planned; /* [npoints] */
    char units[16];
} tc_acqplan;

int tc_acqplan_parse_points(const char *text, size_t len, const char *name, tc_acqplan *out_plan,
                            char *err, size_t errlen);
/* Regular box: correct = origin + spacing * (index along each axis). */
int tc_acqplan_box(const int dim[3], double spacing, tc_vec3 origin, tc_acqplan *out_plan);
void tc_acqplan_fini(tc_acqplan *plan);

/* Order in which to visit the planned points: axes is a permutation string of "ijk", the
 * first letter varying fastest (e.g. "ijk": i fastest); serpentine reverses the fast axis on
 * every other row and the middle axis on every other layer, so consecutive points are
 * neighbours. out_order gets the slots of planned points; returns their count or -1 (bad
 * axes). */
int tc_acqplan_order(const tc_acqplan *plan, const char *axes, int serpentine, int *out_order);

#endif
