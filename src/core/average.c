/* average — stillness detector and running pose average. */
#include "core/average.h"

#include "core/tcmath.h"

#include <math.h>
#include <stdlib.h>

void tc_still_config_default(tc_still_config *cfg)
{
    cfg->window_s = 0.5;
    cfg->max_pos = 0.01;
    cfg->max_angle = 0.1 * M_PI / 180.0;
    cfg->min_samples = 5;
}

int tc_still_config_check(const tc_still_config *cfg)
{
    if (!cfg || !(cfg->window_s > 0) || !isfinite(cfg->window_s) || !(cfg->max_pos > 0) ||
        !isfinite(cfg->max_pos) || !(cfg->max_angle > 0) || !isfinite(cfg->max_angle) ||
        cfg->min_samples < 2)
        return TC_ERR_ARG;
    return TC_OK;
}

struct tc_still {
    tc_still_config cfg;
    int cap, head, n;      /* ring: oldest at head */
    int64_t *t;
    tc_pose *pose;
};

int tc_still_create(const tc_still_config *cfg, int capacity, tc_still **out)
{
    *out = NULL;
    if (tc_still_config_check(cfg) != TC_OK || capacity < cfg->min_samples)
        return TC_ERR_ARG;
    tc_still *st = calloc(1, sizeof *st);
    if (!st)
        return TC_ERR_NOMEM;
    st->cfg = *cfg;
    st->cap = capacity;
    st->t = calloc((size_t)capacity, sizeof *st->t);
    st->pose = calloc((size_t)capacity, sizeof *st->pose);
    if (!st->t || !st->pose) {
        tc_still_destroy(st);
        return TC_ERR_NOMEM;
    }
    *out = st;
    return TC_OK;
}

void tc_still_destroy(tc_still *st)
{
    if (!st)
        return;
    free(st->t);
    free(st->pose);
    free(st);
}

void tc_still_reset(tc_still *st)
{
    st->head = 0;
    st->n = 0;
}

static int pose_finite(const tc_pose *p)
{
    return isfinite(p->p.x) && isfinite(p->p.y) && isfinite(p->p.z) && tc_q_finite(p->q) &&
           tc_q_norm(p->q) > 0.5;
}

int tc_still_add(tc_still *st, int64_t t_ns, const tc_pose *pose, tc_still_state *out)
{
    if (!pose_finite(pose))
        return TC_ERR_ARG;
    if (st->n > 0 && t_ns < st->t[(st->head + st->n - 1) % st->cap])
        tc_still_reset(st);
    if (st->n == st->cap) {
        st->head = (st->head + 1) % st->cap;
        st->n--;
    }
    int slot = (st->head + st->n) % st->cap;
    st->t[slot] = t_ns;
    st->pose[slot] = *pose;
    st->n++;
    /* Drop samples older than the window, but keep one at or beyond its start so the span
     * can reach window_s exactly. */
    int64_t win_ns = (int64_t)(st->cfg.window_s * 1e9);
    while (st->n > 2 && t_ns - st->t[(st->head + 1) % st->cap] >= win_ns) {
        st->head = (st->head + 1) % st->cap;
        st->n--;
    }
    if (!out)
        return TC_OK;
    /* O(window) recomputation: exact, and a window is a few hundred samples at most. */
    tc_avg a;
    tc_avg_init(&a);
    for (int i = 0; i < st->n; i++)
        tc_avg_add(&a, &st->pose[(st->head + i) % st->cap]);
    tc_avg_result r;
    tc_avg_result_get(&a, &r);
    out->n = st->n;
    out->span_s = (double)(t_ns - st->t[st->head]) * 1e-9;
    out->pos_spread = r.pos_sd;
    out->angle_spread = r.angle_sd;
    out->mean = r.mean;
    out->still = st->n >= st->cfg.min_samples && t_ns - st->t[st->head] >= win_ns &&
                 r.pos_sd < st->cfg.max_pos && r.angle_sd < st->cfg.max_angle;
    return TC_OK;
}

void tc_avg_init(tc_avg *a)
{
    *a = (tc_avg){0};
}

int tc_avg_add(tc_avg *a, const tc_pose *pose)
{
    if (!pose_finite(pose))
        return TC_ERR_ARG;
    tc_quat q = tc_q_normalize(pose->q);
    if (a->n == 0) {
        a->p_ref = pose->p;
        a->q_ref = q;
    }
    double d[3] = {pose->p.x - a->p_ref.x, pose->p.y - a->p_ref.y, pose->p.z - a->p_ref.z};
    for (int i = 0; i < 3; i++)
        a->sp[i] += d[i];
    a->spp += d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    tc_quat al = tc_q_align(q, a->q_ref);
    double v[4] = {al.w, al.x, al.y, al.z};
    int k = 0;
    for (int i = 0; i < 4; i++) {
        a->sq[i] += v[i];
        for (int j = i; j < 4; j++)
            a->m[k++] += v[i] * v[j];
    }
    a->n++;
    return TC_OK;
}

int tc_avg_result_get(const tc_avg *a, tc_avg_result *out)
{
    if (a->n < 1)
        return TC_ERR_ARG;
    double n = a->n;
    double mp[3] = {a->sp[0] / n, a->sp[1] / n, a->sp[2] / n};
    out->n = a->n;
    out->mean.p = tc_v3(a->p_ref.x + mp[0], a->p_ref.y + mp[1], a->p_ref.z + mp[2]);
    double var = a->spp / n - (mp[0] * mp[0] + mp[1] * mp[1] + mp[2] * mp[2]);
    out->pos_sd = var > 0 ? sqrt(var) : 0;
    tc_quat qm = tc_q_normalize(tc_q(a->sq[0], a->sq[1], a->sq[2], a->sq[3]));
    out->mean.q = qm;
    /* mean (q_m . q_i)^2 = q_m^T M q_m / n; chordal angle^2 = 4 (1 - that) */
    double v[4] = {qm.w, qm.x, qm.y, qm.z}, s = 0;
    int k = 0;
    for (int i = 0; i < 4; i++)
        for (int j = i; j < 4; j++, k++)
            s += (i == j ? 1.0 : 2.0) * a->m[k] * v[i] * v[j];
    double c2 = 1.0 - s / n;
    out->angle_sd = c2 > 0 ? 2.0 * sqrt(c2) : 0;
    return TC_OK;
}
