/* bench_cold — what a frame costs the daemon after it slept: tc_calib_apply on caches that
 * other work has emptied, against warm caches, and after re-applying the previous frame.
 *
 *   bench_cold --cal CAL.tcal [--sensors N] [--frames F] [--flush MIB] [--rate HZ] [--level L]
 *
 * N sensors (default 4) move along slow closed paths through the calibration's grid, one
 * frame of N samples at a time (as a device frame arrives, default 240 Hz of path time).
 * Per frame, each variant times the daemon's path from "poll() returned" to "frame
 * corrected": read() on an empty nonblocking pipe (a real syscall, standing in for the
 * read of the tty), then tc_calib_apply for the N samples. Variants:
 *   warm            caches as the previous frame left them (the steady-state CPU cost)
 *   cold            before each frame, MIB MiB (default 32) of other data are read, as when
 *                   the daemon slept while other processes ran
 *   cold+prewarm    the same, then the previous frame's samples applied again before the
 *                   timed frame (a daemon could do that just before a frame is due): the
 *                   frame's time, and what the prewarm itself cost
 * Prints per-frame median, p90 and mean in µs. Single thread, CLOCK_MONOTONIC. */
#define _GNU_SOURCE
#include "bench_util.h"
#include "io/calfile.h"
#include "trackcal/calib.h"

#include <fcntl.h>
#include <getopt.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#define MAX_SENSORS 16

/* The tracked (warped) grid at fractional index (u,v,w): trilinear in the vertices, so the
 * samples are where a sensor inside the measured volume would be reported. */
static tc_vec3 tracked_at(const int dim[3], const tc_vec3 *tracked, double u, double v, double w)
{
    double x[3] = {u, v, w};
    int c[3];
    double t[3];
    for (int a = 0; a < 3; a++) {
        c[a] = (int)x[a];
        if (c[a] > dim[a] - 2)
            c[a] = dim[a] - 2;
        t[a] = x[a] - c[a];
    }
    tc_vec3 p = {0, 0, 0};
    for (int corner = 0; corner < 8; corner++) {
        int di = corner & 1, dj = (corner >> 1) & 1, dk = (corner >> 2) & 1;
        double wgt = (di ? t[0] : 1 - t[0]) * (dj ? t[1] : 1 - t[1]) * (dk ? t[2] : 1 - t[2]);
        tc_vec3 q = tracked[(c[0] + di) + dim[0] * ((c[1] + dj) + (size_t)dim[1] * (c[2] + dk))];
        p.x += wgt * q.x;
        p.y += wgt * q.y;
        p.z += wgt * q.z;
    }
    return p;
}

/* Sensor s at time t: a Lissajous path over the inner 80 % of the grid, a slow wobble. */
static tc_pose sample_at(const int dim[3], const tc_vec3 *tracked, int s, double t)
{
    double ph = 2.1 * s, f[3] = {0.31, 0.23, 0.17}, off[3] = {0, 0.7, 1.9}, mul[3] = {1, 1.3, 0.6};
    double x[3];
    for (int a = 0; a < 3; a++)
        x[a] = (dim[a] - 1) * (0.5 + 0.4 * sin(f[a] * t + mul[a] * ph + off[a]));
    tc_pose p;
    p.p = tracked_at(dim, tracked, x[0], x[1], x[2]);
    double ang = 0.3 * sin(0.11 * t + ph);
    p.q = (tc_quat){cos(ang / 2), sin(ang / 2) * 0.6, sin(ang / 2) * 0.8, 0};
    return p;
}

static volatile uint64_t sink;

static void flush_caches(const uint64_t *buf, size_t words)
{
    uint64_t s = 0;
    for (size_t i = 0; i < words; i += 8) /* one word per 64-byte line */
        s += buf[i];
    sink += s;
}

typedef struct {
    const char *name;
    int cold, prewarm;
} variant;

int main(int argc, char **argv)
{
    const char *cal_path = NULL;
    int sensors = 4, frames = 3000, flush_mib = 32, level = 3;
    double rate = 240;
    static const struct option longopts[] = {{"cal", required_argument, NULL, 'c'},
                                             {"sensors", required_argument, NULL, 's'},
                                             {"frames", required_argument, NULL, 'f'},
                                             {"flush", required_argument, NULL, 'm'},
                                             {"rate", required_argument, NULL, 'r'},
                                             {"level", required_argument, NULL, 'l'},
                                             {NULL, 0, NULL, 0}};
    int ch;
    while ((ch = getopt_long(argc, argv, "", longopts, NULL)) != -1) {
        switch (ch) {
        case 'c': cal_path = optarg; break;
        case 's': sensors = atoi(optarg); break;
        case 'f': frames = atoi(optarg); break;
        case 'm': flush_mib = atoi(optarg); break;
        case 'r': rate = atof(optarg); break;
        case 'l': level = atoi(optarg); break;
        default:
            fprintf(stderr, "usage: bench_cold --cal CAL.tcal [--sensors N] [--frames F] [--flush MIB] [--rate HZ] [--level L]\n");
            return 2;
        }
    }
    if (!cal_path || sensors < 1 || sensors > MAX_SENSORS || frames < 10 || frames > 10000000 || flush_mib < 1 ||
        flush_mib > 4096 || !(rate >= 1 && rate <= 10000) || level < 0 || level > 3) {
        fprintf(stderr, "bench_cold: --cal needed; sensors 1..16, frames 10.., flush 1..4096 MiB, rate 1..10000, "
                        "level 0..3\n");
        return 2;
    }
    tc_calib *cal;
    char err[512];
    if (tc_calfile_load(cal_path, &cal, NULL, err, sizeof err) != TC_OK) {
        fprintf(stderr, "bench_cold: %s\n", err);
        return 1;
    }
    int dim[3];
    tc_calib_dims(cal, dim);
    const tc_vec3 *correct, *tracked, *gerr;
    tc_calib_grid_data(cal, &correct, &tracked, &gerr);
    tc_apply_options opt;
    tc_apply_options_default(cal, &opt);
    opt.level = level;

    size_t words = (size_t)flush_mib * 1024 * 1024 / sizeof(uint64_t);
    uint64_t *buf = malloc(words * sizeof *buf);
    double *ns = malloc((size_t)frames * sizeof *ns), *pw = calloc((size_t)frames, sizeof *pw);
    int pfd[2];
    if (!buf || !ns || !pw || pipe2(pfd, O_NONBLOCK) != 0) {
        fprintf(stderr, "bench_cold: out of memory or no pipe\n");
        return 1;
    }
    for (size_t i = 0; i < words; i++)
        buf[i] = i;

    static const variant variants[] = {{"warm", 0, 0}, {"cold", 1, 0}, {"cold+prewarm", 1, 1}};
    printf("bench_cold: %s, grid %dx%dx%d, %d sensors, %d frames at %g Hz of path time, level %d, flush %d MiB\n",
           cal_path, dim[0], dim[1], dim[2], sensors, frames, rate, opt.level, flush_mib);
    printf("%-15s %10s %10s %10s %12s %18s\n", "variant", "median us", "p90 us", "mean us", "at level share",
           "prewarm median us");
    for (size_t v = 0; v < sizeof variants / sizeof variants[0]; v++) {
        tc_result last[MAX_SENSORS];
        tc_pose prev[MAX_SENSORS];
        memset(last, 0, sizeof last);
        long level3 = 0;
        double sum = 0;
        for (int f = 0; f < frames; f++) {
            tc_pose in[MAX_SENSORS];
            for (int s = 0; s < sensors; s++)
                in[s] = sample_at(dim, tracked, s, f / rate);
            if (variants[v].cold)
                flush_caches(buf, words);
            if (variants[v].prewarm) {
                double tw = bench_now_ns();
                for (int s = 0; f > 0 && s < sensors; s++)
                    tc_calib_apply(cal, &opt, &prev[s], &last[s]);
                pw[f] = bench_now_ns() - tw;
            }
            char byte;
            double t0 = bench_now_ns();
            if (read(pfd[0], &byte, 1) > 0) /* never: the pipe stays empty */
                sink++;
            for (int s = 0; s < sensors; s++) {
                tc_calib_apply(cal, &opt, &in[s], &last[s]);
                level3 += last[s].level == level;
            }
            ns[f] = bench_now_ns() - t0;
            sum += ns[f];
            memcpy(prev, in, sizeof prev);
        }
        qsort(ns, (size_t)frames, sizeof *ns, bench_cmp_double);
        printf("%-15s %10.2f %10.2f %10.2f %11.1f%%", variants[v].name, ns[frames / 2] / 1e3,
               ns[(size_t)(frames * 0.9)] / 1e3, sum / frames / 1e3, 100.0 * level3 / ((double)frames * sensors));
        if (variants[v].prewarm) {
            qsort(pw + 1, (size_t)frames - 1, sizeof *pw, bench_cmp_double);
            printf(" %18.2f", pw[1 + (frames - 1) / 2] / 1e3);
        }
        printf("\n");
    }
    free(buf);
    free(ns);
    free(pw);
    close(pfd[0]);
    close(pfd[1]);
    tc_calib_destroy(cal);
    return 0;
}
