/*
 * fuzz_acqlog — tcal-acquire's journal (tc_acqlog_parse) and points plan
 * (tc_acqplan_parse_points) on hostile text: a journal survives crashes and edits,
 * so it is outside input when it is read back.
 *
 * Journal that parses: valid_len ends on a newline within the input, counts agree
 * (present <= npoints, entries = present + superseded), every present point is finite
 * with a quaternion of norm 1 within TC_QUAT_NORM_TOL; re-writing it with the
 * formatters (header + one line per present point) parses again to the same points
 * (lossless %.17g); when complete, the formatted grid is accepted by
 * tc_gridfile_parse, which is what tcal-build reads.
 * Plan that parses: tc_acqplan_order visits exactly the planned points, each once.
 */
#include "fuzz_common.h"

#include "core/tcmath.h"
#include "io/acqlog.h"
#include "io/gridfile.h"

#include <math.h>

static int same_point(const tc_acq_point *a, const tc_acq_point *b)
{
    return a->i == b->i && a->j == b->j && a->k == b->k && a->n == b->n &&
           memcmp(&a->correct, &b->correct, sizeof a->correct) == 0 &&
           memcmp(&a->tracked.p, &b->tracked.p, sizeof a->tracked.p) == 0 &&
           fabs(a->tracked.q.w - b->tracked.q.w) < 1e-12 && fabs(a->tracked.q.x - b->tracked.q.x) < 1e-12 &&
           fabs(a->tracked.q.y - b->tracked.q.y) < 1e-12 && fabs(a->tracked.q.z - b->tracked.q.z) < 1e-12;
}

static void check_log(const tc_acqlog *log, const char *text, size_t len)
{
    FUZZ_CHECK(log->valid_len <= len);
    if (log->valid_len > 0)
        FUZZ_CHECK(text[log->valid_len - 1] == '\n');
    long np = (long)log->meta.dim[0] * log->meta.dim[1] * log->meta.dim[2];
    FUZZ_CHECK(np == log->npoints && np >= 1 && np <= TC_ACQLOG_MAX_POINTS);
    FUZZ_CHECK(log->present >= 0 && log->present <= log->npoints);
    FUZZ_CHECK(log->entries == log->present + log->superseded);
    FUZZ_CHECK(log->last_slot >= -1 && log->last_slot < log->npoints);
    FUZZ_CHECK(fuzz_terminated(log->meta.units, sizeof log->meta.units));
    FUZZ_CHECK(fuzz_terminated(log->meta.source, sizeof log->meta.source));
    int present = 0;
    for (int v = 0; v < log->npoints; v++) {
        const tc_acq_point *p = &log->point[v];
        if (p->line <= 0)
            continue;
        present++;
        FUZZ_CHECK(tc_acqlog_slot(log->meta.dim, p->i, p->j, p->k) == v);
        FUZZ_CHECK(tc_v3_finite(p->correct) && tc_v3_finite(p->tracked.p));
        /* Kept as written (so a rewrite is byte-identical); the grid reader renormalizes. */
        FUZZ_CHECK(tc_q_finite(p->tracked.q) && fabs(tc_q_norm(p->tracked.q) - 1.0) <= TC_QUAT_NORM_TOL);
    }
    FUZZ_CHECK(present == log->present);
}

/* Header + every present point through the formatters, parsed back. */
static void check_rewrite(const tc_acqlog *log)
{
    size_t cap = 4096 + (size_t)log->present * 512, n = 0;
    char *buf = malloc(cap);
    FUZZ_CHECK(buf != NULL);
    int h = tc_acqlog_format_header(&log->meta, buf, cap);
    FUZZ_CHECK(h > 0 && (size_t)h < cap);
    n = (size_t)h;
    for (int v = 0; v < log->npoints; v++) {
        if (log->point[v].line <= 0)
            continue;
        int k = tc_acqlog_format_point(&log->point[v], buf + n, cap - n);
        FUZZ_CHECK(k > 0);
        n += (size_t)k;
    }
    tc_acqlog again;
    char err[256];
    int rc = tc_acqlog_parse(buf, n, "rewrite", &again, err, sizeof err);
    if (rc != 0)
        fprintf(stderr, "re-written journal does not parse: %s\n%.*s", err, (int)n, buf);
    FUZZ_CHECK(rc == 0);
    FUZZ_CHECK(again.present == log->present && again.npoints == log->npoints && again.torn == 0);
    FUZZ_CHECK(again.valid_len == n);
    for (int v = 0; v < log->npoints; v++) {
        FUZZ_CHECK((again.point[v].line > 0) == (log->point[v].line > 0));
        if (log->point[v].line > 0)
            FUZZ_CHECK(same_point(&again.point[v], &log->point[v]));
    }
    tc_acqlog_fini(&again);
    free(buf);

    if (log->present == log->npoints) {
        char *grid = NULL;
        size_t glen = 0;
        FUZZ_CHECK(tc_acqlog_format_grid(log, &grid, &glen, err, sizeof err) == 0);
        tc_gridfile g;
        rc = tc_gridfile_parse(grid, glen, "grid", &g, err, sizeof err);
        if (rc != 0)
            fprintf(stderr, "complete journal's grid is refused by the grid reader: %s\n", err);
        FUZZ_CHECK(rc == 0);
        FUZZ_CHECK(g.grid.dim[0] == log->meta.dim[0] && g.grid.dim[1] == log->meta.dim[1] &&
                   g.grid.dim[2] == log->meta.dim[2]);
        tc_gridfile_fini(&g);
        free(grid);
    } else {
        char *grid = NULL;
        size_t glen = 0;
        err[0] = 'x';
        FUZZ_CHECK(tc_acqlog_format_grid(log, &grid, &glen, err, sizeof err) != 0);
        FUZZ_CHECK(fuzz_terminated(err, sizeof err));
        free(grid);
    }
}

static void check_plan(const char *text, size_t len)
{
    tc_acqplan plan;
    char err[256];
    err[0] = 'x';
    if (tc_acqplan_parse_points(text, len, "fuzz.points", &plan, err, sizeof err) != 0) {
        FUZZ_CHECK(fuzz_terminated(err, sizeof err));
        return;
    }
    FUZZ_CHECK(plan.npoints == plan.dim[0] * plan.dim[1] * plan.dim[2]);
    int planned = 0;
    for (int v = 0; v < plan.npoints; v++)
        planned += plan.planned[v] != 0;
    int *order = malloc((size_t)plan.npoints * sizeof *order);
    unsigned char *seen = calloc((size_t)plan.npoints, 1);
    FUZZ_CHECK(order && seen);
    static const char *const axes[] = {"ijk", "kji", "jik"};
    for (int a = 0; a < 3; a++) {
        memset(seen, 0, (size_t)plan.npoints);
        int n = tc_acqplan_order(&plan, axes[a], a & 1, order);
        FUZZ_CHECK(n == planned);
        for (int i = 0; i < n; i++) {
            FUZZ_CHECK(order[i] >= 0 && order[i] < plan.npoints && plan.planned[order[i]] && !seen[order[i]]);
            seen[order[i]] = 1;
        }
    }
    FUZZ_CHECK(tc_acqplan_order(&plan, "iij", 0, order) == -1);
    free(order);
    free(seen);
    tc_acqplan_fini(&plan);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    char *text = fuzz_dup(data, size);
    tc_acqlog log;
    char err[256];
    err[0] = 'x';
    int rc = tc_acqlog_parse(text, size, "fuzz.partial", &log, err, sizeof err);
    if (rc == 0) {
        check_log(&log, text, size);
        check_rewrite(&log);
        tc_acqlog_fini(&log);
    } else {
        FUZZ_CHECK(rc == -1);
        FUZZ_CHECK(fuzz_terminated(err, sizeof err) && strncmp(err, "fuzz.partial", 12) == 0);
    }
    check_plan(text, size);
    free(text);
    return 0;
}
