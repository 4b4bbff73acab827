/*
 * fuzz_csv — the CSV dialect parser (tc_csv_parse, and tc_csv_parse_rows for input in
 * pieces) on hostile files.
 *
 * On success every header name, cell and metadata string is a readable C string,
 * rows carry increasing source lines after the header, tc_csv_col finds each column,
 * and the number helpers accept or refuse each cell without crashing.
 * On failure err says "name:line: ...".
 */
#include "fuzz_common.h"

#include "io/csv.h"
#include "io/gridfile.h"

#include <math.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    char *text = fuzz_dup(data, size);
    tc_csv csv;
    char err[256];
    err[0] = 'x';
    int rc = tc_csv_parse(text, size, "fuzz.csv", &csv, err, sizeof err);
    if (rc != 0) {
        FUZZ_CHECK(rc == -1);
        FUZZ_CHECK(fuzz_terminated(err, sizeof err));
        FUZZ_CHECK(strncmp(err, "fuzz.csv:", 9) == 0);
        free(text);
        return 0;
    }
    FUZZ_CHECK(csv.ncols >= 0 && csv.nrows >= 0 && csv.nmeta >= 0);
    for (int c = 0; c < csv.ncols; c++) {
        FUZZ_CHECK(csv.cols[c] != NULL);
        int k = tc_csv_col(&csv, csv.cols[c]);
        FUZZ_CHECK(k >= 0 && k <= c && strcmp(csv.cols[k], csv.cols[c]) == 0);
    }
    int prev = csv.header_line;
    for (int r = 0; r < csv.nrows; r++) {
        FUZZ_CHECK(csv.row_line[r] > prev);
        prev = csv.row_line[r];
        for (int c = 0; c < csv.ncols; c++) {
            const char *cell = csv.cell[r][c];
            FUZZ_CHECK(cell != NULL);
            (void)strlen(cell);
            double d;
            if (tc_parse_double(cell, &d) == 0)
                FUZZ_CHECK(isfinite(d));
            long v;
            if (tc_parse_int(cell, -1000, 1000, &v) == 0)
                FUZZ_CHECK(v >= -1000 && v <= 1000);
        }
    }
    for (int m = 0; m < csv.nmeta; m++) {
        FUZZ_CHECK(csv.meta[m].key != NULL && csv.meta[m].value != NULL);
        FUZZ_CHECK(csv.meta[m].line >= 1);
        if (csv.header_line > 0)
            FUZZ_CHECK(csv.meta[m].line < csv.header_line);
        FUZZ_CHECK(tc_csv_meta_get(&csv, csv.meta[m].key) != NULL);
        tc_quat q;
        if (tc_parse_quat_list(csv.meta[m].value, &q) == 0)
            FUZZ_CHECK(isfinite(q.w) && fabs(sqrt(q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z) - 1.0) < 1e-9);
    }
    /* Streaming (tcal-apply): the same text in two pieces cut after a line end, the first
     * through tc_csv_parse, the rest through tc_csv_parse_rows, gives the same rows. */
    const char eol = tc_csv_eol(text, size);
    size_t cut = size / 2;
    while (cut > 0 && text[cut - 1] != eol)
        cut--;
    tc_csv a, b;
    char e2[256];
    if (cut > 0 && tc_csv_eol(text, cut) == eol && tc_csv_parse(text, cut, "fuzz.csv", &a, e2, sizeof e2) == 0) {
        int line = 1;
        for (size_t i = 0; i < cut; i++)
            line += text[i] == eol;
        int rc2 = tc_csv_parse_rows(text + cut, size - cut, "fuzz.csv", line, eol, &a, &b, e2, sizeof e2);
        FUZZ_CHECK(rc2 == 0);
        FUZZ_CHECK(a.ncols == csv.ncols && b.ncols == csv.ncols && a.nrows + b.nrows == csv.nrows);
        for (int r = 0; r < csv.nrows; r++) {
            const tc_csv *pc = r < a.nrows ? &a : &b;
            const int pr = r < a.nrows ? r : r - a.nrows;
            FUZZ_CHECK(pc->row_line[pr] == csv.row_line[r]);
            for (int c = 0; c < csv.ncols; c++)
                FUZZ_CHECK(strcmp(pc->cell[pr][c], csv.cell[r][c]) == 0);
        }
        tc_csv_fini(&b);
        tc_csv_fini(&a);
    }
    tc_csv_fini(&csv);
    free(text);
    return 0;
}
