/* rng — seeded pseudo-random numbers for the simulator: xoshiro256** seeded through
 * splitmix64, so a seed gives the same integer stream on every machine. */
#ifndef TCP_RNG_H
#define TCP_RNG_H

#include <stdint.h>

typedef struct {
    uint64_t s[4];
    int have_spare;   /* Box-Muller makes normals in pairs */
    double spare;
} tcp_rng;

void tcp_rng_init(tcp_rng *rng, uint64_t seed);
uint64_t tcp_rng_next(tcp_rng *rng);
/* Uniform in [0, 1), 53 bits. */
double tcp_rng_uniform(tcp_rng *rng);
/* Standard normal. */
double tcp_rng_normal(tcp_rng *rng);

#endif
