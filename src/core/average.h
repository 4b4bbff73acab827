/* average — stillness detection and pose averaging for grid acquisition (Borst Section 3.2:
 * "1000 successive readings were taken and averaged"; quaternions by sign-aligned barycenter
 * and renormalization).
 *
 * Pure: samples in (pose + caller's timestamp in ns), decisions out. No clocks, no I/O; the
 * only allocation is the detector's window buffer in tc_still_create().
 *
 * Spreads are RMS figures: position spread = sqrt(mean |p - p_mean|^2); angle spread =
 * sqrt(mean (2 sin(theta_i / 2))^2), theta_i the rotation from the mean orientation to sample
 * i (the chordal form, equal to the angle to first order; exact enough for a stillness test
 * and for the sub-degree spreads of a held sensor). */
#ifndef TC_AVERAGE_H
#define TC_AVERAGE_H

#include "trackcal/calib.h"

#include <stdint.h>

typedef struct {
    double window_s;    /* the sensor must have been still for this long, e.g. 0.5 */
    double max_pos;     /* RMS position spread limit over the window (units of the poses) */
    double max_angle;   /* RMS angle spread limit over the window, radians */
    int min_samples;    /* fewest samples a window must hold to count (>= 2) */
} tc_still_config;

void tc_still_config_default(tc_still_config *out_cfg);
/* TC_OK or TC_ERR_ARG (non-positive / non-finite limits, min_samples < 2). */
int tc_still_config_check(const tc_still_config *cfg);

typedef struct tc_still tc_still;

/* capacity: most samples the window can hold (rate * window_s with margin); samples beyond
 * it push the oldest out, so an over-full window just covers less time. */
int tc_still_create(const tc_still_config *cfg, int capacity, tc_still **out_still);
void tc_still_destroy(tc_still *st);
/* Forget every sample (the sensor was moved on purpose, or a new point starts). */
void tc_still_reset(tc_still *st);

typedef struct {
    int still;          /* the window spans window_s and both spreads are under the limits */
    int n;              /* samples in the window */
    double span_s;      /* newest - oldest timestamp */
    double pos_spread;  /* RMS, as above */
    double angle_spread; /* RMS, radians */
    tc_pose mean;       /* mean pose of the window */
} tc_still_state;

/* Add one sample. t_ns must not decrease (a decrease resets the window: clock trouble is
 * treated as motion). Non-finite poses are ignored (returns TC_ERR_ARG). out_state may be
 * NULL. */
int tc_still_add(tc_still *st, int64_t t_ns, const tc_pose *pose, tc_still_state *out_state);

/* Running average of one held pose. Caller-owned, no allocation: sums relative to the first
 * sample (no cancellation for positions far from the origin) and the quaternion second
 * moment, so the angle spread needs no second pass. */
typedef struct {
    int n;
    tc_vec3 p_ref;
    tc_quat q_ref;
    double sp[3], spp;      /* sum of (p - p_ref), sum of |p - p_ref|^2 */
    double sq[4];           /* sum of q aligned to q_ref */
    double m[10];           /* upper triangle of sum q q^T (sign-free) */
} tc_avg;

void tc_avg_init(tc_avg *avg);
/* Returns TC_OK, or TC_ERR_ARG for a non-finite pose or a zero quaternion (not counted). */
int tc_avg_add(tc_avg *avg, const tc_pose *pose);

typedef struct {
    int n;
    tc_pose mean;       /* positions arithmetic mean; quaternion barycenter renormalized, w >= 0 not forced */
    double pos_sd;      /* RMS distance from the mean position */
    double angle_sd;    /* RMS chordal angle from the mean orientation, radians */
} tc_avg_result;

/* TC_OK, or TC_ERR_ARG when no sample was added. */
int tc_avg_result_get(const tc_avg *avg, tc_avg_result *out_result);

#endif
