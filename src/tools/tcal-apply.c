/* tcal-apply — correct recorded samples with a calibration (CSV in, CSV out). */
#include "io/cliopt.h"
#include "io/atomic.h"
#include "io/calfile.h"
#include "io/csv.h"
#include "io/gridfile.h"
#include "io/names.h"
#include "core/tcmath.h"
#include "trackcal/calib.h"

#include <getopt.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define EXIT_DATA 1
#define EXIT_USAGE 2

static void usage(FILE *f)
{
    fprintf(f,
            "usage: tcal-apply CAL.tcal [--level 0|1|2|3] [--solver newton|simplex] [--max-steps N]\n"
            "                  [-i IN.csv] [-o OUT.csv] [< IN.csv > OUT.csv]\n"
            "\n"
            "Correct recorded samples. The input needs columns x,y,z,qw,qx,qy,qz (any order; other\n"
            "columns pass through untouched). The output has the same columns with corrected poses,\n"
            "plus level (applied), region (grid|shell|outside) and flags (TC_FLAG_* bits); existing\n"
            "columns of those names are replaced. Level 0 passes poses through.\n"
            "\n"
            "  --level N        highest level to apply (default 3)\n"
            "  --solver S       level-3 inverse solver (default: the blob's)\n"
            "  --max-steps N    level-3 step cap (default: the blob's)\n"
            "  -i FILE          read FILE instead of standard input\n"
            "  -o FILE          write FILE atomically instead of standard output\n"
            "  -h, --help         this text\n"
            "\n"
            "Exit status: 0 success, 1 bad input data or I/O error, 2 usage error.\n");
}

/* Append a CSV field, quoting it if it needs quotes. */
static void put_field(FILE *f, const char *s)
{
    if (strpbrk(s, ",\"\n\r") == NULL) {
        fputs(s, f);
        return;
    }
    fputc('"', f);
    for (; *s; s++) {
        if (*s == '"')
            fputc('"', f);
        fputc(*s, f);
    }
    fputc('"', f);
}

int main(int argc, char **argv)
{
    static const struct option longopts[] = {{"level", required_argument, NULL, 'l'},
                                             {"solver", required_argument, NULL, 's'},
                                             {"max-steps", required_argument, NULL, 'm'},
                                             {"help", no_argument, NULL, 'h'},
                                             {NULL, 0, NULL, 0}};
    long level = 3, max_steps = 0;
    int solver = -1, c;
    const char *in_path = "-", *out_path = NULL;
    for (int li = -1; (c = getopt_long(argc, argv, "i:o:h", longopts, &li)) != -1; li = -1) {
        if (tc_cli_empty_value("tcal-apply", c, longopts, li))
            return EXIT_USAGE;
        switch (c) {
        case 'l':
            if (tc_parse_int(optarg, 0, 3, &level)) {
                fprintf(stderr, "tcal-apply: --level: expected 0, 1, 2 or 3, got '%s'\n", optarg);
                return EXIT_USAGE;
            }
            break;
        case 's':
            if ((solver = tc_name_parse(tc_names_solver, optarg)) < 0) {
                fprintf(stderr, "tcal-apply: --solver: expected newton|simplex, got '%s'\n", optarg);
                return EXIT_USAGE;
            }
            break;
        case 'm':
            if (tc_parse_int(optarg, 1, 100000, &max_steps)) {
                fprintf(stderr, "tcal-apply: --max-steps: expected an integer 1..100000, got '%s'\n", optarg);
                return EXIT_USAGE;
            }
            break;
        case 'i': in_path = optarg; break;
        case 'o': out_path = optarg; break;
        case 'h': usage(stdout); return 0;
        default: usage(stderr); return EXIT_USAGE;
        }
    }
    if (optind != argc - 1) {
        fprintf(stderr, "tcal-apply: expected one CAL.tcal\n");
        usage(stderr);
        return EXIT_USAGE;
    }
    char err[512];
    int rc = EXIT_DATA;
    tc_calib *cal = NULL;
    char *text = NULL, *obuf = NULL;
    size_t len, olen = 0;
    tc_csv csv = {0};
    FILE *out = NULL;
    if (tc_calfile_load(argv[optind], &cal, NULL, err, sizeof err) != TC_OK) {
        fprintf(stderr, "tcal-apply: %s\n", err);
        goto out;
    }
    if (tc_read_file(in_path, &text, &len, 1u << 30, err, sizeof err) != 0) {
        fprintf(stderr, "tcal-apply: %s\n", err);
        goto out;
    }
    const char *in_name = strcmp(in_path, "-") == 0 ? "<stdin>" : in_path;
    if (tc_csv_parse(text, len, in_name, &csv, err, sizeof err) != 0) {
        fprintf(stderr, "tcal-apply: %s\n", err);
        goto out;
    }
    static const char *const need[7] = {"x", "y", "z", "qw", "qx", "qy", "qz"};
    int col[7];
    for (int i = 0; i < 7; i++)
        if ((col[i] = tc_csv_col(&csv, need[i])) < 0) {
            fprintf(stderr, "tcal-apply: %s:%d: header lacks column '%s' (need x,y,z,qw,qx,qy,qz)\n", in_name,
                    csv.header_line, need[i]);
            goto out;
        }
    static const char *const added[3] = {"level", "region", "flags"};
    int acol[3];
    int ncols = csv.ncols;
    for (int i = 0; i < 3; i++)
        acol[i] = tc_csv_col(&csv, added[i]) >= 0 ? tc_csv_col(&csv, added[i]) : ncols++;

    tc_apply_options ao;
    tc_apply_options_default(cal, &ao);
    ao.level = (int)level;
    if (solver >= 0 && solver != ao.solver) {
        ao.solver = solver;
        ao.max_steps = 0;
    }
    if (max_steps)
        ao.max_steps = (int)max_steps;

    out = out_path ? open_memstream(&obuf, &olen) : stdout;
    if (!out) {
        fprintf(stderr, "tcal-apply: out of memory\n");
        goto out;
    }
    for (int i = 0; i < ncols; i++) {
        if (i)
            fputc(',', out);
        put_field(out, i < csv.ncols ? csv.cols[i] : added[i == acol[0] ? 0 : i == acol[1] ? 1 : 2]);
    }
    fputc('\n', out);
    char num[7][40], extra[3][16];
    for (int r = 0; r < csv.nrows; r++) {
        double v[7];
        for (int i = 0; i < 7; i++)
            if (tc_parse_double(csv.cell[r][col[i]], &v[i]) != 0) {
                fprintf(stderr, "tcal-apply: %s:%d: column '%s': expected a finite number, got '%s'\n", in_name,
                        csv.row_line[r], need[i], csv.cell[r][col[i]]);
                goto out;
            }
        for (int i = 0; i < 3; i++)
            if (fabs(v[i]) > TC_COORD_MAX) {
                fprintf(stderr, "tcal-apply: %s:%d: column '%s': %g is beyond any tracker's range (|x| <= %g)\n",
                        in_name, csv.row_line[r], need[i], v[i], TC_COORD_MAX);
                goto out;
            }
        tc_pose in = {{v[0], v[1], v[2]}, {v[3], v[4], v[5], v[6]}};
        double qn = tc_q_norm(in.q);
        if (fabs(qn - 1) > TC_QUAT_NORM_TOL) {
            fprintf(stderr, "tcal-apply: %s:%d: quaternion has norm %.6g, expected 1 within %g\n", in_name,
                    csv.row_line[r], qn, TC_QUAT_NORM_TOL);
            goto out;
        }
        in.q = tc_q_normalize(in.q);
        tc_result res;
        if (tc_calib_apply(cal, &ao, &in, &res) != TC_OK) {
            fprintf(stderr, "tcal-apply: %s:%d: sample rejected\n", in_name, csv.row_line[r]);
            goto out;
        }
        const double o[7] = {res.pose.p.x, res.pose.p.y, res.pose.p.z, res.pose.q.w,
                             res.pose.q.x, res.pose.q.y, res.pose.q.z};
        for (int i = 0; i < 7; i++)
            snprintf(num[i], sizeof num[i], "%.17g", o[i]);
        snprintf(extra[0], sizeof extra[0], "%d", res.level);
        snprintf(extra[1], sizeof extra[1], "%s", tc_name_of(tc_names_region, res.region));
        snprintf(extra[2], sizeof extra[2], "%u", res.flags);
        for (int i = 0; i < ncols; i++) {
            if (i)
                fputc(',', out);
            const char *s = NULL;
            for (int k = 0; k < 7 && level > 0; k++) /* level 0: the input's own digits */
                if (col[k] == i)
                    s = num[k];
            for (int k = 0; k < 3; k++)
                if (acol[k] == i)
                    s = extra[k];
            put_field(out, s ? s : csv.cell[r][i]);
        }
        fputc('\n', out);
    }
    if (out_path) {
        int bad = fclose(out) != 0;
        out = NULL;
        if (bad || tc_atomic_write(out_path, obuf, olen, err, sizeof err) != 0) {
            fprintf(stderr, "tcal-apply: %s\n", bad ? "out of memory" : err);
            goto out;
        }
    } else if (fflush(stdout) != 0 || ferror(stdout)) {
        fprintf(stderr, "tcal-apply: write error on standard output\n");
        goto out;
    }
    rc = 0;
out:
    if (out && out != stdout)
        fclose(out);
    free(obuf);
    free(text);
    tc_csv_fini(&csv);
    tc_calib_destroy(cal);
    return rc;
}
