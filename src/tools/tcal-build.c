/* tcal-build — turn grid measurements into a calibration blob; describe a blob. */
#include "core/tcmath.h"
#include "io/calfile.h"
#include "io/csv.h"
#include "io/gridfile.h"
#include "io/names.h"
#include "trackcal/calib.h"

#include <getopt.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define EXIT_DATA 1
#define EXIT_USAGE 2

static void usage(FILE *f)
{
    fprintf(f,
            "usage: tcal-build GRID.csv -o CAL.tcal [options]\n"
            "       tcal-build --info CAL.tcal\n"
            "\n"
            "Build the three calibration levels (rigid transform, tetrahedral mesh, tricubic\n"
            "spline) from grid measurements and write them to a calibration blob.\n"
            "\n"
            "  -o, --output FILE        blob to write (atomically)\n"
            "      --rigid svd|simplex  level-1 method (default svd: closed form)\n"
            "      --tets A|B|average   level-2 tetrahedrization (default average)\n"
            "      --no-shell           no transition shell around the grid\n"
            "      --shell-scale S      shell thickness in cells (default 1)\n"
            "      --end not-a-knot|natural   spline end condition (default not-a-knot)\n"
            "      --solver newton|simplex    default level-3 inverse (default newton)\n"
            "      --max-steps N        default step cap of the level-3 inverse\n"
            "      --position spline|affine|trilinear   level-3 position correction\n"
            "      --orientation tricubic|trilinear     level-3 orientation correction\n"
            "  -q, --quiet              print nothing but errors\n"
            "      --info FILE          describe a blob and exit\n"
            "  -h, --help               this text\n"
            "\n"
            "Exit status: 0 success, 1 bad input data or I/O error, 2 usage error.\n");
}

static int parse_enum(const tc_name *table, const char *opt, const char *arg, int *out)
{
    int v = tc_name_parse(table, arg);
    if (v < 0) {
        char buf[128];
        fprintf(stderr, "tcal-build: --%s: expected %s, got '%s'\n", opt, tc_name_list(table, buf, sizeof buf), arg);
        return -1;
    }
    *out = v;
    return 0;
}

static double rot_angle_deg(const double R[9])
{
    double c = (R[0] + R[4] + R[8] - 1) / 2;
    return acos(fmax(-1.0, fmin(1.0, c))) * 180 / M_PI;
}

static int info(const char *path)
{
    char err[512];
    tc_calib *cal;
    tc_provenance prov;
    if (tc_calfile_load(path, &cal, &prov, err, sizeof err) != TC_OK) {
        fprintf(stderr, "tcal-build: %s\n", err);
        return EXIT_DATA;
    }
    const tc_build_options *o = tc_calib_options(cal);
    int dim[3];
    tc_calib_dims(cal, dim);
    double R[9];
    tc_vec3 t;
    tc_calib_rigid(cal, R, &t, NULL);
    char when[64] = "unknown";
    time_t bt = (time_t)prov.build_time;
    struct tm tm;
    if (prov.build_time > 0 && gmtime_r(&bt, &tm))
        strftime(when, sizeof when, "%Y-%m-%dT%H:%M:%SZ", &tm);
    printf("calibration   %s\n", path);
    printf("id            %08x\n", tc_calib_id(cal));
    printf("grid          %dx%dx%d (%d points)%s\n", dim[0], dim[1], dim[2], dim[0] * dim[1] * dim[2],
           tc_calib_has_orientation(cal) ? ", with orientation" : ", position only");
    printf("units         %s\n", prov.units[0] ? prov.units : "(not given)");
    printf("source        %s (fnv1a64 %016llx)\n", prov.source_name[0] ? prov.source_name : "?",
           (unsigned long long)prov.source_hash);
    printf("built         %s\n", when);
    printf("level 1       %s; rotation %.4f deg, translation (%.6g, %.6g, %.6g)\n",
           tc_name_of(tc_names_rigid, o->rigid_method), rot_angle_deg(R), t.x, t.y, t.z);
    printf("level 2       tetrahedrization %s, shell %s (scale %g)\n", tc_name_of(tc_names_tets, o->tets),
           o->shell ? "on" : "off", o->shell_scale);
    printf("level 3       %s spline, solver %s (cap %d), position %s, orientation %s\n",
           tc_name_of(tc_names_end, o->spline_end), tc_name_of(tc_names_solver, o->solver), o->max_steps,
           tc_name_of(tc_names_pos, o->pos_interp), tc_name_of(tc_names_ori, o->ori_interp));
    tc_calib_destroy(cal);
    if (fflush(stdout) != 0 || ferror(stdout)) {
        fprintf(stderr, "tcal-build: write error on standard output\n");
        return EXIT_DATA;
    }
    return 0;
}

int main(int argc, char **argv)
{
    static const struct option longopts[] = {
        {"output", required_argument, NULL, 'o'},   {"rigid", required_argument, NULL, 'r'},
        {"tets", required_argument, NULL, 't'},     {"no-shell", no_argument, NULL, 'S'},
        {"shell-scale", required_argument, NULL, 's'}, {"end", required_argument, NULL, 'e'},
        {"solver", required_argument, NULL, 'v'},   {"max-steps", required_argument, NULL, 'm'},
        {"position", required_argument, NULL, 'p'}, {"orientation", required_argument, NULL, 'O'},
        {"quiet", no_argument, NULL, 'q'},          {"info", required_argument, NULL, 'i'},
        {"help", no_argument, NULL, 'h'},           {NULL, 0, NULL, 0}};
    tc_build_options opt;
    tc_build_options_default(&opt);
    const char *output = NULL;
    int quiet = 0, c;
    long lv;
    double dv;
    while ((c = getopt_long(argc, argv, "o:qh", longopts, NULL)) != -1) {
        switch (c) {
        case 'o': output = optarg; break;
        case 'r': if (parse_enum(tc_names_rigid, "rigid", optarg, &opt.rigid_method)) return EXIT_USAGE; break;
        case 't': if (parse_enum(tc_names_tets, "tets", optarg, &opt.tets)) return EXIT_USAGE; break;
        case 'S': opt.shell = 0; break;
        case 's':
            if (tc_parse_double(optarg, &dv) || !(dv > 0 && dv <= 10)) {
                fprintf(stderr, "tcal-build: --shell-scale: expected a number in (0, 10], got '%s'\n", optarg);
                return EXIT_USAGE;
            }
            opt.shell_scale = dv;
            break;
        case 'e': if (parse_enum(tc_names_end, "end", optarg, &opt.spline_end)) return EXIT_USAGE; break;
        case 'v': if (parse_enum(tc_names_solver, "solver", optarg, &opt.solver)) return EXIT_USAGE; break;
        case 'm':
            if (tc_parse_int(optarg, 1, 100000, &lv)) {
                fprintf(stderr, "tcal-build: --max-steps: expected an integer 1..100000, got '%s'\n", optarg);
                return EXIT_USAGE;
            }
            opt.max_steps = (int)lv;
            break;
        case 'p': if (parse_enum(tc_names_pos, "position", optarg, &opt.pos_interp)) return EXIT_USAGE; break;
        case 'O': if (parse_enum(tc_names_ori, "orientation", optarg, &opt.ori_interp)) return EXIT_USAGE; break;
        case 'q': quiet = 1; break;
        case 'i': return info(optarg);
        case 'h': usage(stdout); return 0;
        default: usage(stderr); return EXIT_USAGE;
        }
    }
    if (optind != argc - 1 || !output) {
        fprintf(stderr, "tcal-build: expected one GRID.csv and -o CAL.tcal\n");
        usage(stderr);
        return EXIT_USAGE;
    }
    const char *gridpath = argv[optind];
    char err[512];
    char *text;
    size_t len;
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    if (tc_read_file(gridpath, &text, &len, 512u << 20, err, sizeof err) != 0) {
        fprintf(stderr, "tcal-build: %s\n", err);
        return EXIT_DATA;
    }
    tc_gridfile gf;
    if (tc_gridfile_parse(text, len, gridpath, &gf, err, sizeof err) != 0) {
        fprintf(stderr, "tcal-build: %s\n", err);
        free(text);
        return EXIT_DATA;
    }
    tc_provenance prov;
    memset(&prov, 0, sizeof prov);
    prov.source_hash = tc_fnv1a64(text, len);
    prov.build_time = (int64_t)time(NULL);
    const char *base = strrchr(gridpath, '/');
    snprintf(prov.source_name, sizeof prov.source_name, "%s", base ? base + 1 : gridpath);
    snprintf(prov.units, sizeof prov.units, "%s", gf.units);
    free(text);
    if (gf.q_tracked && !gf.has_q_correct && !quiet)
        fprintf(stderr, "tcal-build: warning: %s has orientations but no '# q_correct:' line; "
                        "assuming the identity (measure it with tcal-acquire qcorrect)\n", gridpath);

    tc_calib *cal;
    tc_build_report rep;
    int rc = tc_calib_build(&gf.grid, &opt, &cal, &rep);
    if (rc != TC_OK) {
        fprintf(stderr, "tcal-build: %s: cannot build: %s\n", gridpath, tc_strerror(rc));
        tc_gridfile_fini(&gf);
        return EXIT_DATA;
    }
    uint32_t id;
    size_t size;
    if (tc_calfile_save(output, cal, &prov, &id, &size, err, sizeof err) != TC_OK) {
        fprintf(stderr, "tcal-build: %s\n", err);
        tc_calib_destroy(cal);
        tc_gridfile_fini(&gf);
        return EXIT_DATA;
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    double ms = (t1.tv_sec - t0.tv_sec) * 1e3 + (t1.tv_nsec - t0.tv_nsec) / 1e6;
    if (!quiet) {
        double R[9];
        tc_vec3 t;
        tc_calib_rigid(cal, R, &t, NULL);
        const char *u = gf.units[0] ? gf.units : "units";
        printf("grid        %s: %dx%dx%d points%s\n", gridpath, gf.grid.dim[0], gf.grid.dim[1], gf.grid.dim[2],
               gf.q_tracked ? ", with orientation" : ", position only");
        printf("level 1     residual rms %.4f %s, max %.4f %s; rotation %.3f deg\n", rep.rigid_rms, u,
               rep.rigid_max, u, rot_angle_deg(R));
        printf("level 2     %d tetrahedra per tetrahedrization (%s), shell %s\n", rep.ntets,
               tc_name_of(tc_names_tets, opt.tets), opt.shell ? "on" : "off");
        printf("level 3     %s tricubic spline, solver %s\n", tc_name_of(tc_names_end, opt.spline_end),
               tc_name_of(tc_names_solver, opt.solver));
        if (rep.nfolded > 0) {
            printf("warning     %d folded cell(s): the warp is too strong for this grid resolution there:\n",
                   rep.nfolded);
            int n = rep.nfolded < TC_REPORT_MAX_FOLDS ? rep.nfolded : TC_REPORT_MAX_FOLDS;
            for (int f = 0; f < n; f++)
                printf("              cell (%d,%d,%d)\n", rep.folded_cells[f][0], rep.folded_cells[f][1],
                       rep.folded_cells[f][2]);
        }
        printf("wrote       %s (%zu bytes, id %08x) in %.1f ms\n", output, size, id, ms);
    }
    tc_calib_destroy(cal);
    tc_gridfile_fini(&gf);
    return 0;
}
