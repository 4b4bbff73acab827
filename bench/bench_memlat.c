/* bench_memlat — latency of one dependent load from a working set of a given size (a
 * pointer chase through a random cyclic permutation of 64-byte lines), the floor under any
 * lookup whose data do not fit in the caches: e.g. a level-2 lookup on a 25x25x25 mesh
 * (17 MB per tetrahedrization) with uniformly random samples needs at least one such load
 * per step of its dependency chain (voxel -> candidate list -> barycentric map -> vertices).
 *
 * usage: bench_memlat [max_MiB [loads]]   (defaults 128 and 2000000)
 * Prints ns per load for 0.25 MiB .. max_MiB, doubling. */
#include "bench_util.h"
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

int main(int argc, char **argv)
{
    const double max_mib = argc > 1 ? atof(argv[1]) : 128;
    const long loads = argc > 2 ? atol(argv[2]) : 2000000;
    if (!(max_mib >= 0.25) || max_mib > 4096 || loads < 1) {
        fprintf(stderr, "usage: bench_memlat [max_MiB (0.25..4096) [loads]]\n");
        return 2;
    }
    uint64_t rng = 0x2545F4914F6CDD1Dull;
    printf("working set   ns per dependent load\n");
    for (double mib = 0.25; mib <= max_mib; mib *= 2) {
        const size_t n = (size_t)(mib * 1024 * 1024 / 64); /* lines */
        size_t *line = malloc(n * 64), *perm = malloc(n * sizeof *perm);
        if (!line || !perm) {
            fprintf(stderr, "bench_memlat: out of memory at %.2f MiB\n", mib);
            return 1;
        }
        for (size_t i = 0; i < n; i++)
            perm[i] = i;
        for (size_t i = n - 1; i > 0; i--) { /* Fisher-Yates with an LCG: a random cycle order */
            rng = rng * 6364136223846793005ull + 1442695040888963407ull;
            size_t j = (size_t)((rng >> 33) % (i + 1)), t = perm[i];
            perm[i] = perm[j];
            perm[j] = t;
        }
        const size_t stride = 64 / sizeof(size_t);
        for (size_t i = 0; i < n; i++)
            line[perm[i] * stride] = perm[(i + 1) % n] * stride;
        size_t p = 0;
        for (long k = 0; k < loads / 4; k++) /* warm-up */
            p = line[p];
        double t0 = bench_now_ns();
        for (long k = 0; k < loads; k++)
            p = line[p];
        double dt = bench_now_ns() - t0;
        printf("%8.2f MiB   %6.1f%s\n", mib, dt / loads, p == (size_t)-1 ? "!" : "");
        free(line);
        free(perm);
    }
    return 0;
}
