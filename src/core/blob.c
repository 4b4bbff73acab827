/* blob — the calibration file format: explicit little-endian, sectioned, CRC-32 trailer.
 *
 *   offset 0   "TCALBLOB" magic (8 bytes)
 *          8   u16 major version, u16 minor version
 *         12   u32 flags (0)
 *         16   u64 total file length, trailer included
 *         24   sections: u32 tag (4 ASCII bytes, LE), u32 count/variant, u64 payload length, payload
 *   len - 4    u32 CRC-32 (IEEE 802.3, as zlib's crc32) of bytes [0, len - 4)
 *
 * Readers skip unknown tags (minor versions add sections); a different major is refused.
 * Every field is validated on load: sizes, ranges, finiteness, index bounds, checksum. */
#include "core/calib_internal.h"

#include "core/tcmath.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define BLOB_MAGIC "TCALBLOB"
#define BLOB_MAJOR 1
#define BLOB_MINOR 0
#define BLOB_HEADER 24
#define MAX_VOXELS (1 << 24)

#define TAG(a, b, c, d) ((uint32_t)(a) | (uint32_t)(b) << 8 | (uint32_t)(c) << 16 | (uint32_t)(d) << 24)
enum {
    TAG_OPTS = TAG('O', 'P', 'T', 'S'),
    TAG_PROV = TAG('P', 'R', 'O', 'V'),
    TAG_GRID = TAG('G', 'R', 'I', 'D'),
    TAG_RIGD = TAG('R', 'I', 'G', 'D'),
    TAG_MESH = TAG('M', 'E', 'S', 'H'),
    TAG_SPLN = TAG('S', 'P', 'L', 'N'),
    TAG_AFFN = TAG('A', 'F', 'F', 'N'),
    TAG_REPT = TAG('R', 'E', 'P', 'T'),
};

/* ---- CRC-32 (reflected polynomial 0xEDB88320), table computed on the stack per call. */
static uint32_t crc32_ieee(const uint8_t *p, size_t n)
{
    uint32_t table[256];
    for (uint32_t i = 0; i < 256; i++) {
        uint32_t c = i;
        for (int k = 0; k < 8; k++)
            c = c & 1 ? 0xEDB88320u ^ (c >> 1) : c >> 1;
        table[i] = c;
    }
    uint32_t crc = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; i++)
        crc = table[(crc ^ p[i]) & 0xFF] ^ (crc >> 8);
    return crc ^ 0xFFFFFFFFu;
}

/* ---- writer */
typedef struct {
    uint8_t *buf;
    size_t len, cap;
    int oom;
} wbuf;

static void w_bytes(wbuf *w, const void *p, size_t n)
{
    if (w->oom)
        return;
    if (w->len + n > w->cap) {
        size_t nc = w->cap ? w->cap : 4096;
        while (nc < w->len + n)
            nc *= 2;
        uint8_t *nb = realloc(w->buf, nc);
        if (!nb) {
            w->oom = 1;
            return;
        }
        w->buf = nb;
        w->cap = nc;
    }
    memcpy(w->buf + w->len, p, n);
    w->len += n;
}

static void w_u64(wbuf *w, uint64_t v)
{
    uint8_t b[8];
    for (int i = 0; i < 8; i++)
        b[i] = (uint8_t)(v >> (8 * i));
    w_bytes(w, b, 8);
}

static void w_u32(wbuf *w, uint32_t v)
{
    uint8_t b[4] = {(uint8_t)v, (uint8_t)(v >> 8), (uint8_t)(v >> 16), (uint8_t)(v >> 24)};
    w_bytes(w, b, 4);
}

static void w_u16(wbuf *w, uint16_t v)
{
    uint8_t b[2] = {(uint8_t)v, (uint8_t)(v >> 8)};
    w_bytes(w, b, 2);
}

static void w_i32(wbuf *w, int32_t v) { w_u32(w, (uint32_t)v); }

static void w_f64(wbuf *w, double d)
{
    uint64_t v;
    memcpy(&v, &d, 8);
    w_u64(w, v);
}

static void w_f64s(wbuf *w, const double *d, size_t n)
{
    for (size_t i = 0; i < n; i++)
        w_f64(w, d[i]);
}

static void w_i32s(wbuf *w, const int32_t *d, size_t n)
{
    for (size_t i = 0; i < n; i++)
        w_i32(w, d[i]);
}

static void w_str(wbuf *w, const char *s, size_t field)
{
    char tmp[256] = {0};
    snprintf(tmp, sizeof tmp, "%s", s);
    w_bytes(w, tmp, field);
}

/* Begin a section; returns the offset of its length field. */
static size_t w_section(wbuf *w, uint32_t tag, uint32_t variant)
{
    w_u32(w, tag);
    w_u32(w, variant);
    size_t at = w->len;
    w_u64(w, 0);
    return at;
}

static void w_end_section(wbuf *w, size_t at)
{
    if (w->oom)
        return;
    uint64_t n = w->len - at - 8;
    for (int i = 0; i < 8; i++)
        w->buf[at + i] = (uint8_t)(n >> (8 * i));
}

static void w_spline(wbuf *w, const tc_tricubic *s, uint32_t which)
{
    size_t at = w_section(w, TAG_SPLN, which);
    for (int a = 0; a < 3; a++)
        w_i32(w, s->dim[a]);
    w_i32(w, s->ncomp);
    w_i32(w, s->end);
    size_t ncell = (size_t)(s->dim[0] - 1) * (s->dim[1] - 1) * (s->dim[2] - 1);
    w_u64(w, ncell * (size_t)s->ncomp * 64);
    w_f64s(w, s->coef, ncell * (size_t)s->ncomp * 64);
    w_end_section(w, at);
}

static void w_mesh(wbuf *w, const tc_tetmesh *m, uint32_t which)
{
    size_t at = w_section(w, TAG_MESH, which);
    for (int a = 0; a < 3; a++)
        w_i32(w, m->dim[a]);
    w_i32(w, m->shell);
    w_i32(w, m->parity);
    w_i32(w, m->nverts);
    w_f64s(w, (const double *)m->vert, 3 * (size_t)m->nverts);
    w_f64s(w, (const double *)m->err, 3 * (size_t)m->nverts);
    w_f64s(w, (const double *)m->qerr, 4 * (size_t)m->nverts);
    w_i32(w, m->ntets);
    w_i32s(w, (const int32_t *)m->tet, 4 * (size_t)m->ntets);
    w_f64s(w, (const double *)m->bary, 12 * (size_t)m->ntets);
    w_bytes(w, m->tflags, (size_t)m->ntets);
    w_i32s(w, m->tcell, (size_t)m->ntets);
    w_f64s(w, m->vlo, 3);
    w_f64s(w, m->vinv, 3);
    for (int a = 0; a < 3; a++)
        w_i32(w, m->vdim[a]);
    size_t nvox = (size_t)m->vdim[0] * m->vdim[1] * m->vdim[2];
    w_i32s(w, m->voff, nvox + 1);
    w_i32(w, m->nvtet);
    w_i32s(w, m->vtet, (size_t)m->nvtet);
    w_end_section(w, at);
}

int tc_calib_save(const tc_calib *c, const tc_provenance *prov, uint8_t **out_buf, size_t *out_len)
{
    if (!c || !out_buf || !out_len)
        return TC_ERR_ARG;
    wbuf w = {0};
    w_bytes(&w, BLOB_MAGIC, 8);
    w_u16(&w, BLOB_MAJOR);
    w_u16(&w, BLOB_MINOR);
    w_u32(&w, 0);
    w_u64(&w, 0); /* total length, patched below */

    size_t at = w_section(&w, TAG_OPTS, 0);
    const tc_build_options *o = &c->opt;
    w_i32(&w, o->rigid_method);
    w_i32(&w, o->tets);
    w_i32(&w, o->shell);
    w_f64(&w, o->shell_scale);
    w_i32(&w, o->spline_end);
    w_i32(&w, o->solver);
    w_i32(&w, o->max_steps);
    w_i32(&w, o->pos_interp);
    w_i32(&w, o->ori_interp);
    w_end_section(&w, at);

    at = w_section(&w, TAG_PROV, 0);
    tc_provenance none;
    if (!prov) {
        memset(&none, 0, sizeof none);
        prov = &none;
    }
    w_u64(&w, prov->source_hash);
    w_u64(&w, (uint64_t)prov->build_time);
    w_str(&w, prov->source_name, sizeof prov->source_name);
    w_str(&w, prov->units, sizeof prov->units);
    w_end_section(&w, at);

    at = w_section(&w, TAG_GRID, 0);
    for (int a = 0; a < 3; a++)
        w_i32(&w, c->dim[a]);
    w_i32(&w, c->has_ori);
    w_f64s(&w, &c->q_correct.w, 4);
    w_f64s(&w, (const double *)c->correct, 3 * (size_t)c->npts);
    w_f64s(&w, (const double *)c->tracked, 3 * (size_t)c->npts);
    w_f64s(&w, (const double *)c->err, 3 * (size_t)c->npts);
    w_f64s(&w, (const double *)c->qerr, 4 * (size_t)c->npts);
    w_end_section(&w, at);

    at = w_section(&w, TAG_RIGD, 0);
    w_f64s(&w, c->rigid.R, 9);
    w_f64s(&w, &c->rigid.t.x, 3);
    w_f64s(&w, &c->rigid.q.w, 4);
    w_end_section(&w, at);

    for (int m = 0; m < c->nmesh; m++)
        w_mesh(&w, &c->mesh[m], (uint32_t)m);
    w_spline(&w, &c->fwd, 0);
    w_spline(&w, &c->cpos, 1);
    w_spline(&w, &c->cq, 2);

    at = w_section(&w, TAG_AFFN, 0);
    w_f64s(&w, c->T, 12);
    w_f64s(&w, c->Tinv, 12);
    w_end_section(&w, at);

    at = w_section(&w, TAG_REPT, 0);
    w_f64(&w, c->report.rigid_rms);
    w_f64(&w, c->report.rigid_max);
    w_i32(&w, c->report.ntets);
    w_i32(&w, c->report.nfolded);
    for (int f = 0; f < TC_REPORT_MAX_FOLDS; f++)
        for (int a = 0; a < 3; a++)
            w_i32(&w, c->report.folded_cells[f][a]);
    w_end_section(&w, at);

    if (w.oom) {
        free(w.buf);
        return TC_ERR_NOMEM;
    }
    uint64_t total = w.len + 4;
    for (int i = 0; i < 8; i++)
        w.buf[16 + i] = (uint8_t)(total >> (8 * i));
    w_u32(&w, crc32_ieee(w.buf, w.len));
    if (w.oom) {
        free(w.buf);
        return TC_ERR_NOMEM;
    }
    *out_buf = w.buf;
    *out_len = w.len;
    return TC_OK;
}

/* ---- reader */
typedef struct {
    const uint8_t *p;
    size_t len, pos;
    char *err;
    size_t errlen;
    const char *section;
    int failed;
} rbuf;

static int r_fail(rbuf *r, const char *fmt, ...)
{
    if (r->failed)
        return -1;
    r->failed = 1;
    if (r->err && r->errlen) {
        int n = snprintf(r->err, r->errlen, "section %s at byte %zu: ", r->section, r->pos);
        if (n >= 0 && (size_t)n < r->errlen) {
            va_list ap;
            va_start(ap, fmt);
            vsnprintf(r->err + n, r->errlen - (size_t)n, fmt, ap);
            va_end(ap);
        }
    }
    return -1;
}

static int r_need(rbuf *r, size_t n)
{
    if (r->failed)
        return -1;
    if (n > r->len - r->pos)
        return r_fail(r, "truncated (needs %zu more bytes, %zu left)", n, r->len - r->pos);
    return 0;
}

static uint64_t r_u64(rbuf *r)
{
    if (r_need(r, 8))
        return 0;
    uint64_t v = 0;
    for (int i = 0; i < 8; i++)
        v |= (uint64_t)r->p[r->pos + i] << (8 * i);
    r->pos += 8;
    return v;
}

static uint32_t r_u32(rbuf *r)
{
    if (r_need(r, 4))
        return 0;
    const uint8_t *b = r->p + r->pos;
    r->pos += 4;
    return (uint32_t)b[0] | (uint32_t)b[1] << 8 | (uint32_t)b[2] << 16 | (uint32_t)b[3] << 24;
}

static int32_t r_i32(rbuf *r) { return (int32_t)r_u32(r); }

static double r_f64(rbuf *r)
{
    uint64_t v = r_u64(r);
    double d;
    memcpy(&d, &v, 8);
    return d;
}

/* Read n finite doubles into a new array. */
static double *r_f64s(rbuf *r, size_t n, const char *what)
{
    if (r->failed)
        return NULL;
    if (n > (r->len - r->pos) / 8) {
        r_fail(r, "%s: %zu values do not fit in the remaining %zu bytes", what, n, r->len - r->pos);
        return NULL;
    }
    double *d = malloc((n ? n : 1) * sizeof *d);
    if (!d) {
        r_fail(r, "%s: out of memory", what);
        return NULL;
    }
    for (size_t i = 0; i < n; i++) {
        d[i] = r_f64(r);
        if (!isfinite(d[i])) {
            r_fail(r, "%s[%zu] is not finite", what, i);
            free(d);
            return NULL;
        }
    }
    return d;
}

static void r_f64_into(rbuf *r, double *d, size_t n, const char *what)
{
    for (size_t i = 0; i < n && !r->failed; i++) {
        d[i] = r_f64(r);
        if (!r->failed && !isfinite(d[i]))
            r_fail(r, "%s[%zu] is not finite", what, i);
    }
}

/* Read n int32 each in [lo, hi]. */
static int32_t *r_i32s(rbuf *r, size_t n, int32_t lo, int32_t hi, const char *what)
{
    if (r->failed)
        return NULL;
    if (n > (r->len - r->pos) / 4) {
        r_fail(r, "%s: %zu values do not fit in the remaining %zu bytes", what, n, r->len - r->pos);
        return NULL;
    }
    int32_t *d = malloc((n ? n : 1) * sizeof *d);
    if (!d) {
        r_fail(r, "%s: out of memory", what);
        return NULL;
    }
    for (size_t i = 0; i < n; i++) {
        d[i] = r_i32(r);
        if (d[i] < lo || d[i] > hi) {
            r_fail(r, "%s[%zu] = %d outside %d..%d", what, i, (int)d[i], (int)lo, (int)hi);
            free(d);
            return NULL;
        }
    }
    return d;
}

static int r_int_in(rbuf *r, int lo, int hi, const char *what)
{
    int32_t v = r_i32(r);
    if (!r->failed && (v < lo || v > hi))
        r_fail(r, "%s = %d outside %d..%d", what, (int)v, lo, hi);
    return (int)v;
}

static int quats_unit(rbuf *r, const double *q, size_t n, const char *what)
{
    for (size_t i = 0; i < n; i++) {
        double s = q[4 * i] * q[4 * i] + q[4 * i + 1] * q[4 * i + 1] + q[4 * i + 2] * q[4 * i + 2] +
                   q[4 * i + 3] * q[4 * i + 3];
        if (fabs(s - 1) > 1e-6)
            return r_fail(r, "%s[%zu] is not a unit quaternion (norm^2 %.9g)", what, i, s);
    }
    return 0;
}

static int read_dims(rbuf *r, int dim[3], int lo, const char *what)
{
    for (int a = 0; a < 3; a++)
        dim[a] = r_int_in(r, lo, 1002, what);
    if (r->failed)
        return -1;
    if ((long)dim[0] * dim[1] * dim[2] > 2200000)
        return r_fail(r, "%s %dx%dx%d too large", what, dim[0], dim[1], dim[2]);
    return 0;
}

static int read_spline(rbuf *r, tc_calib *c, tc_tricubic *s, int ncomp)
{
    int dim[3];
    if (read_dims(r, dim, 2, "spline dims"))
        return -1;
    if (memcmp(dim, c->dim, sizeof dim) != 0)
        return r_fail(r, "spline dims %dx%dx%d differ from the grid's", dim[0], dim[1], dim[2]);
    int nc = r_int_in(r, ncomp, ncomp, "spline components");
    int end = r_int_in(r, 0, 1, "spline end condition");
    uint64_t n = r_u64(r);
    size_t want = (size_t)(dim[0] - 1) * (dim[1] - 1) * (dim[2] - 1) * (size_t)ncomp * 64;
    if (!r->failed && n != want)
        return r_fail(r, "spline has %llu coefficients, expected %zu", (unsigned long long)n, want);
    double *coef = r_f64s(r, want, "spline coefficients");
    if (!coef)
        return -1;
    memcpy(s->dim, dim, sizeof dim);
    s->ncomp = nc;
    s->end = end;
    s->coef = coef;
    return 0;
}

/* Nothing derived is trusted from a file: rebuild the mesh from its vertex data, check the
 * stored topology matches exactly and the stored barycentric maps to rounding (another
 * compiler may round differently), then run on the rebuilt arrays. */
static int verify_mesh(rbuf *r, tc_tetmesh *m)
{
    tc_tetmesh chk;
    if (tc_tetmesh_from_vertices(m->dim, m->shell, m->parity, m->vert, m->err, m->qerr, &chk) != TC_OK)
        return r_fail(r, "mesh vertices do not form a usable mesh");
    int bad = chk.ntets != m->ntets || memcmp(chk.tet, m->tet, (size_t)m->ntets * sizeof *m->tet) != 0 ||
              memcmp(chk.tcell, m->tcell, (size_t)m->ntets * sizeof *m->tcell) != 0;
    for (int t = 0; t < m->ntets && !bad; t++) {
        if ((chk.tflags[t] ^ m->tflags[t]) & TC_TET_SHELL)
            bad = 1;
        for (int i = 0; i < 12 && !bad; i++) {
            double a = chk.bary[t][i], b = m->bary[t][i];
            bad = fabs(a - b) > 1e-9 * (1 + fabs(a));
        }
    }
    if (bad) {
        tc_tetmesh_fini(&chk);
        return r_fail(r, "mesh tetrahedra or barycentric maps disagree with its vertices");
    }
    tc_tetmesh_fini(m);
    *m = chk;
    return 0;
}

static int read_mesh(rbuf *r, tc_calib *c, tc_tetmesh *m)
{
    memset(m, 0, sizeof *m);
    int dim[3];
    if (read_dims(r, dim, 2, "mesh dims"))
        return -1;
    m->shell = r_int_in(r, 0, 1, "mesh shell");
    m->parity = r_int_in(r, 0, 1, "mesh parity");
    if (r->failed)
        return -1;
    for (int a = 0; a < 3; a++)
        if (dim[a] != c->dim[a] + 2 * m->shell)
            return r_fail(r, "mesh dims %dx%dx%d do not match grid + shell", dim[0], dim[1], dim[2]);
    memcpy(m->dim, dim, sizeof dim);
    int nverts = dim[0] * dim[1] * dim[2];
    m->nverts = r_int_in(r, nverts, nverts, "mesh vertex count");
    if (r->failed)
        return -1;
    m->vert = (tc_vec3 *)r_f64s(r, 3 * (size_t)nverts, "mesh vertices");
    m->err = (tc_vec3 *)r_f64s(r, 3 * (size_t)nverts, "mesh error vectors");
    m->qerr = (tc_quat *)r_f64s(r, 4 * (size_t)nverts, "mesh error quaternions");
    if (r->failed || quats_unit(r, (const double *)m->qerr, (size_t)nverts, "mesh error quaternion"))
        return -1;
    int ncells = (dim[0] - 1) * (dim[1] - 1) * (dim[2] - 1);
    m->ntets = r_int_in(r, 5 * ncells, 5 * ncells, "mesh tet count");
    if (r->failed)
        return -1;
    m->tet = (int32_t(*)[4])r_i32s(r, 4 * (size_t)m->ntets, 0, nverts - 1, "mesh tet vertex");
    m->bary = (double(*)[12])r_f64s(r, 12 * (size_t)m->ntets, "mesh barycentric maps");
    if (r_need(r, (size_t)m->ntets))
        return -1;
    m->tflags = malloc((size_t)m->ntets);
    if (!m->tflags)
        return r_fail(r, "out of memory");
    memcpy(m->tflags, r->p + r->pos, (size_t)m->ntets);
    r->pos += (size_t)m->ntets;
    for (int t = 0; t < m->ntets; t++)
        if (m->tflags[t] & ~(TC_TET_SHELL | TC_TET_INVERTED | TC_TET_DEGENERATE | TC_TET_NEARFOLD))
            return r_fail(r, "mesh tet %d has unknown flags 0x%02x", t, m->tflags[t]);
    m->tcell = r_i32s(r, (size_t)m->ntets, 0, ncells - 1, "mesh tet cell");
    r_f64_into(r, m->vlo, 3, "voxel origin");
    r_f64_into(r, m->vinv, 3, "voxel scale");
    for (int a = 0; a < 3 && !r->failed; a++) {
        m->vdim[a] = r_int_in(r, 1, MAX_VOXELS, "voxel dims");
        if (!r->failed && !(m->vinv[a] > 0))
            return r_fail(r, "voxel scale[%d] must be positive", a);
    }
    if (r->failed)
        return -1;
    long long nvox = (long long)m->vdim[0] * m->vdim[1] * m->vdim[2];
    if (nvox > MAX_VOXELS)
        return r_fail(r, "voxel index %dx%dx%d too large", m->vdim[0], m->vdim[1], m->vdim[2]);
    m->voff = r_i32s(r, (size_t)nvox + 1, 0, INT32_MAX, "voxel offsets");
    m->nvtet = r_int_in(r, 0, INT32_MAX, "voxel list length");
    if (r->failed)
        return -1;
    if (m->voff[0] != 0 || m->voff[nvox] != m->nvtet)
        return r_fail(r, "voxel offsets do not span the list (0..%d)", m->nvtet);
    for (long long v = 0; v < nvox; v++)
        if (m->voff[v + 1] < m->voff[v])
            return r_fail(r, "voxel offsets decrease at voxel %lld", v);
    m->vtet = r_i32s(r, (size_t)m->nvtet, 0, m->ntets - 1, "voxel tet list");
    if (r->failed)
        return -1;
    return verify_mesh(r, m);
}

int tc_calib_load(const uint8_t *buf, size_t len, tc_calib **out, tc_provenance *out_prov, char *err,
                  size_t errlen)
{
    if (!buf || !out)
        return TC_ERR_ARG;
    *out = NULL;
    if (err && errlen)
        err[0] = 0;
    rbuf r = {buf, len, 0, err, errlen, "header", 0};
    if (len < 8 || memcmp(buf, BLOB_MAGIC, 8) != 0) {
        r_fail(&r, "not a trackcal calibration blob (bad magic)");
        return TC_ERR_MAGIC;
    }
    if (len < BLOB_HEADER + 4) {
        r_fail(&r, "truncated: %zu bytes is shorter than the header", len);
        return TC_ERR_FORMAT;
    }
    r.pos = 8;
    unsigned major = buf[8] | buf[9] << 8, minor = buf[10] | buf[11] << 8;
    if (major != BLOB_MAJOR) {
        r_fail(&r, "format version %u.%u, this build reads %d.x", major, minor, BLOB_MAJOR);
        return TC_ERR_VERSION;
    }
    r.pos = 12;
    r_u32(&r);
    uint64_t total = r_u64(&r);
    if (total != len) {
        r_fail(&r, "file is %zu bytes but its header says %llu (truncated or padded)", len,
               (unsigned long long)total);
        return TC_ERR_FORMAT;
    }
    uint32_t want = (uint32_t)buf[len - 4] | (uint32_t)buf[len - 3] << 8 | (uint32_t)buf[len - 2] << 16 |
                    (uint32_t)buf[len - 1] << 24;
    uint32_t got = crc32_ieee(buf, len - 4);
    if (want != got) {
        r.section = "trailer";
        r.pos = len - 4;
        r_fail(&r, "checksum mismatch (stored %08x, computed %08x): the file is corrupt", want, got);
        return TC_ERR_CHECKSUM;
    }
    r.len = len - 4;

    tc_calib *c = calloc(1, sizeof *c);
    if (!c)
        return TC_ERR_NOMEM;
    c->id = got;
    int have_opts = 0, have_grid = 0, have_rigid = 0, have_affine = 0, have_spline[3] = {0, 0, 0};
    int have_mesh[2] = {0, 0};
    tc_provenance prov;
    memset(&prov, 0, sizeof prov);
    while (r.pos < r.len && !r.failed) {
        r.section = "table";
        uint32_t tag = r_u32(&r), variant = r_u32(&r);
        uint64_t slen = r_u64(&r);
        if (r.failed)
            break;
        if (slen > r.len - r.pos) {
            r_fail(&r, "section length %llu runs past the end", (unsigned long long)slen);
            break;
        }
        size_t end = r.pos + (size_t)slen;
        rbuf s = r;
        s.len = end;
        char tagname[5] = {(char)(tag & 0xFF), (char)(tag >> 8 & 0xFF), (char)(tag >> 16 & 0xFF),
                           (char)(tag >> 24), 0};
        for (int i = 0; i < 4; i++)
            if (tagname[i] < 0x20 || tagname[i] > 0x7e)
                tagname[i] = '?';
        s.section = tagname;
        switch (tag) {
        case TAG_OPTS:
            c->opt.rigid_method = r_int_in(&s, 0, 1, "rigid method");
            c->opt.tets = r_int_in(&s, 1, 3, "tetrahedrization");
            c->opt.shell = r_int_in(&s, 0, 1, "shell");
            c->opt.shell_scale = r_f64(&s);
            if (!s.failed && !(c->opt.shell_scale > 0 && c->opt.shell_scale <= 10))
                r_fail(&s, "shell scale %g outside (0, 10]", c->opt.shell_scale);
            c->opt.spline_end = r_int_in(&s, 0, 1, "spline end");
            c->opt.solver = r_int_in(&s, 0, 1, "solver");
            c->opt.max_steps = r_int_in(&s, 0, 100000, "max steps");
            c->opt.pos_interp = r_int_in(&s, 0, 2, "position interpolation");
            c->opt.ori_interp = r_int_in(&s, 0, 1, "orientation interpolation");
            have_opts = 1;
            break;
        case TAG_PROV:
            prov.source_hash = r_u64(&s);
            prov.build_time = (int64_t)r_u64(&s);
            if (!r_need(&s, sizeof prov.source_name + sizeof prov.units)) {
                memcpy(prov.source_name, s.p + s.pos, sizeof prov.source_name);
                s.pos += sizeof prov.source_name;
                memcpy(prov.units, s.p + s.pos, sizeof prov.units);
                s.pos += sizeof prov.units;
                prov.source_name[sizeof prov.source_name - 1] = 0;
                prov.units[sizeof prov.units - 1] = 0;
            }
            break;
        case TAG_GRID:
            if (have_grid) {
                r_fail(&s, "duplicate section");
                break;
            }
            if (read_dims(&s, c->dim, 2, "grid dims"))
                break;
            c->npts = c->dim[0] * c->dim[1] * c->dim[2];
            c->has_ori = r_int_in(&s, 0, 1, "has orientation");
            r_f64_into(&s, &c->q_correct.w, 4, "q_correct");
            if (!s.failed)
                quats_unit(&s, &c->q_correct.w, 1, "q_correct");
            c->correct = (tc_vec3 *)r_f64s(&s, 3 * (size_t)c->npts, "correct positions");
            c->tracked = (tc_vec3 *)r_f64s(&s, 3 * (size_t)c->npts, "tracked positions");
            c->err = (tc_vec3 *)r_f64s(&s, 3 * (size_t)c->npts, "error vectors");
            c->qerr = (tc_quat *)r_f64s(&s, 4 * (size_t)c->npts, "error quaternions");
            if (!s.failed)
                quats_unit(&s, (const double *)c->qerr, (size_t)c->npts, "error quaternion");
            have_grid = 1;
            break;
        case TAG_RIGD:
            r_f64_into(&s, c->rigid.R, 9, "rotation");
            r_f64_into(&s, &c->rigid.t.x, 3, "translation");
            r_f64_into(&s, &c->rigid.q.w, 4, "rotation quaternion");
            if (!s.failed) {
                quats_unit(&s, &c->rigid.q.w, 1, "rotation quaternion");
                double Rq[9];
                tc_q_to_mat(c->rigid.q, Rq);
                for (int i = 0; i < 9 && !s.failed; i++)
                    if (fabs(Rq[i] - c->rigid.R[i]) > 1e-9)
                        r_fail(&s, "rotation matrix and quaternion disagree");
            }
            have_rigid = 1;
            break;
        case TAG_MESH:
            if (!have_grid || variant > 1 || have_mesh[variant] || c->nmesh != (int)variant) {
                r_fail(&s, "mesh section %u out of order or duplicated", variant);
                break;
            }
            c->nmesh++;
            if (read_mesh(&s, c, &c->mesh[variant]) == 0)
                have_mesh[variant] = 1;
            break;
        case TAG_SPLN:
            if (!have_grid || variant > 2 || have_spline[variant]) {
                r_fail(&s, "spline section %u out of order or duplicated", variant);
                break;
            }
            {
                tc_tricubic *t = variant == 0 ? &c->fwd : variant == 1 ? &c->cpos : &c->cq;
                if (read_spline(&s, c, t, variant == 2 ? 4 : 3) == 0)
                    have_spline[variant] = 1;
            }
            break;
        case TAG_AFFN:
            r_f64_into(&s, c->T, 12, "affine T");
            r_f64_into(&s, c->Tinv, 12, "affine T^-1");
            have_affine = 1;
            break;
        case TAG_REPT:
            c->report.rigid_rms = r_f64(&s);
            c->report.rigid_max = r_f64(&s);
            c->report.ntets = r_int_in(&s, 0, INT32_MAX, "report tets");
            c->report.nfolded = r_int_in(&s, 0, INT32_MAX, "report folds");
            for (int f = 0; f < TC_REPORT_MAX_FOLDS; f++)
                for (int a = 0; a < 3; a++)
                    c->report.folded_cells[f][a] = r_int_in(&s, 0, 1002, "report folded cell");
            break;
        default:
            s.pos = end; /* unknown section of a later minor version */
            break;
        }
        if (s.failed) {
            r.failed = 1;
            break;
        }
        if (s.pos != end) {
            r_fail(&s, "section has %zu unread bytes (inconsistent length)", end - s.pos);
            r.failed = 1;
            break;
        }
        r.pos = end;
    }
    if (!r.failed) {
        r.section = "table";
        const char *missing = !have_opts ? "OPTS" : !have_grid ? "GRID" : !have_rigid ? "RIGD"
                              : !have_affine ? "AFFN" : !have_spline[0] || !have_spline[1] || !have_spline[2] ? "SPLN"
                              : !have_mesh[0] ? "MESH" : NULL;
        int want_meshes = c->opt.tets == TC_TETS_AVERAGE ? 2 : 1;
        if (missing)
            r_fail(&r, "required section %s missing", missing);
        else if (c->nmesh != want_meshes)
            r_fail(&r, "%d mesh section(s) for tetrahedrization option %d", c->nmesh, c->opt.tets);
        else if (c->mesh[0].shell != c->opt.shell)
            r_fail(&r, "mesh shell flag disagrees with the options");
    }
    if (r.failed) {
        tc_calib_destroy(c);
        return TC_ERR_FORMAT;
    }
    tc_calib_finish(c);
    if (out_prov)
        *out_prov = prov;
    *out = c;
    return TC_OK;
}
