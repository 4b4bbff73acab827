/* out_igtl — OpenIGTLink TRANSFORM server. Wire format: proto/igtl_wire. */
#define _GNU_SOURCE /* accept4 */
#include "daemon/out_igtl.h"

#include "core/tcmath.h"
#include "daemon/log.h"
#include "daemon/out_tcp.h"
#include "proto/igtl_wire.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

typedef struct {
    int fd;
    unsigned id;
    struct sockaddr_in peer;
    tcd_outq out;
    uint8_t hdr[IGW_HEADER_LEN]; /* the header being read */
    size_t hdr_len;
    uint64_t skip;               /* body bytes still to discard */
    uint64_t transforms, ignored;
    int64_t last_write_ns;       /* igtl_interval */
    int dead;
    int pfd_index;
} gclient;

struct tcd_igtlout {
    tcd_daemon *d;
    int64_t interval_ns;         /* igtl_interval */
    int lfd;
    gclient **clients;
    int nclients, max_clients;
    unsigned next_id;
    tcd_accept_rest rest;        /* accept() out of descriptors */
    char names[TCD_BATCH_MAX][IGW_DEVICE_LEN + 1]; /* device name of sensor i+1 */
    uint8_t frame[TCD_BATCH_MAX * IGW_TRANSFORM_MSG_LEN];
    int warned_units;
};

static void client_close(gclient *c, const char *why)
{
    if (c->dead)
        return;
    char who[48];
    tcd_peer_name(&c->peer, who, sizeof who);
    tcd_info("igtl client %u (%s): %s (%llu transforms sent, %llu messages ignored)", c->id, who, why,
             (unsigned long long)c->transforms, (unsigned long long)c->ignored);
    close(c->fd);
    c->fd = -1;
    c->dead = 1;
}

static void client_free(gclient *c)
{
    if (c->fd >= 0)
        close(c->fd);
    tcd_outq_fini(&c->out);
    free(c);
}

static void reap(tcd_igtlout *g)
{
    for (int i = 0; i < g->nclients;) {
        if (g->clients[i]->dead) {
            client_free(g->clients[i]);
            g->clients[i] = g->clients[--g->nclients];
        } else {
            i++;
        }
    }
}

static void client_flush(gclient *c)
{
    if (!c->dead && tcd_outq_flush(&c->out, c->fd) < 0) {
        char why[96];
        snprintf(why, sizeof why, "write failed: %s", strerror(errno));
        client_close(c, why);
    }
}

int tcd_igtlout_create(tcd_daemon *d, tcd_igtlout **out_g, char *err, size_t errlen)
{
    const tcd_config *cfg = &d->cfg;
    tcd_igtlout *g = calloc(1, sizeof *g);
    if (!g || !(g->clients = calloc((size_t)cfg->igtl_max_clients, sizeof *g->clients))) {
        free(g);
        snprintf(err, errlen, "igtl: out of memory");
        return -1;
    }
    g->d = d;
    g->max_clients = cfg->igtl_max_clients;
    g->interval_ns = (int64_t)cfg->igtl_interval_ms * 1000000;
    for (int i = 0; i < TCD_BATCH_MAX; i++)
        tcd_igtl_device_name(cfg, i + 1, g->names[i], sizeof g->names[i]);
    char why[200];
    if (tcd_tcp_listen(cfg->igtl_host, cfg->igtl_port, &g->lfd, why, sizeof why) < 0) {
        snprintf(err, errlen, "igtl: %s", why);
        free(g->clients);
        free(g);
        return -1;
    }
    *out_g = g;
    return 0;
}

void tcd_igtlout_destroy(tcd_igtlout *g)
{
    if (!g)
        return;
    for (int i = 0; i < g->nclients; i++)
        client_free(g->clients[i]);
    if (g->lfd >= 0)
        close(g->lfd);
    free(g->clients);
    free(g);
}

int tcd_igtlout_nclients(const tcd_igtlout *g) { return g ? g->nclients : 0; }
int tcd_igtlout_max_pollfds(const tcd_igtlout *g) { return g ? 1 + g->max_clients : 0; }

int tcd_igtlout_pollfds(tcd_igtlout *g, struct pollfd *pfd, int max)
{
    reap(g);
    if (max < 1)
        return 0;
    int n = 0;
    pfd[n++] = (struct pollfd){.fd = g->lfd, .events = g->nclients < g->max_clients ? tcd_accept_events(&g->rest) : 0};
    for (int i = 0; i < g->nclients; i++) {
        gclient *c = g->clients[i];
        c->pfd_index = -1;
        if (n < max) {
            c->pfd_index = n;
            pfd[n++] = (struct pollfd){.fd = c->fd, .events = (short)(POLLIN | (c->out.len ? POLLOUT : 0))};
        }
    }
    return n;
}

/* Client input: whole headers are checked, bodies skipped unread. Requests (GET_TRANSFORM,
 * STT_TDATA, ...) are ignored: every client gets the stream anyway. */
static void client_readable(gclient *c)
{
    for (int budget = 0; budget < 16 && !c->dead; budget++) {
        uint8_t buf[4096];
        ssize_t r = recv(c->fd, buf, sizeof buf, MSG_DONTWAIT);
        if (r == 0) {
            client_close(c, "disconnected");
            return;
        }
        if (r < 0) {
            if (errno == EINTR)
                continue;
            if (errno == ECONNRESET) {
                client_close(c, "disconnected (reset)");
            } else if (errno != EAGAIN && errno != EWOULDBLOCK) {
                char why[96];
                snprintf(why, sizeof why, "read failed: %s", strerror(errno));
                client_close(c, why);
            }
            return;
        }
        size_t off = 0;
        while (off < (size_t)r) {
            if (c->skip) {
                size_t k = (size_t)r - off < c->skip ? (size_t)r - off : (size_t)c->skip;
                c->skip -= k;
                off += k;
                continue;
            }
            size_t k = IGW_HEADER_LEN - c->hdr_len;
            if (k > (size_t)r - off)
                k = (size_t)r - off;
            memcpy(c->hdr + c->hdr_len, buf + off, k);
            c->hdr_len += k;
            off += k;
            if (c->hdr_len < IGW_HEADER_LEN)
                break;
            igw_header h;
            int rc = igw_header_decode(c->hdr, IGW_HEADER_LEN, IGW_MAX_IN_BODY, &h);
            if (rc != IGW_OK) {
                char why[96];
                snprintf(why, sizeof why, "not OpenIGTLink (%s)", igw_strerror(rc));
                client_close(c, why);
                return;
            }
            tcd_debug("igtl client %u: %s '%s' (%llu bytes) ignored", c->id, h.type, h.device,
                      (unsigned long long)h.body_size);
            c->ignored++;
            c->skip = h.body_size;
            c->hdr_len = 0;
        }
    }
}

static void accept_clients(tcd_igtlout *g, int64_t now_ns)
{
    while (g->nclients < g->max_clients) {
        struct sockaddr_in peer;
        socklen_t pl = sizeof peer;
        int fd = accept4(g->lfd, (struct sockaddr *)&peer, &pl, SOCK_NONBLOCK | SOCK_CLOEXEC);
        if (fd < 0) {
            tcd_accept_failed(&g->rest, errno, "igtl", now_ns);
            return;
        }
        tcd_accept_ok(&g->rest, "igtl");
        char who[48];
        tcd_peer_name(&peer, who, sizeof who);
        if (pl < sizeof peer || peer.sin_family != AF_INET || !tcd_peer_allowed(&g->d->cfg, &peer)) {
            tcd_debug("igtl: refused connection from %s (not an allowed network)", who);
            close(fd);
            continue;
        }
        gclient *c = calloc(1, sizeof *c);
        if (!c || tcd_outq_init(&c->out, (size_t)g->d->cfg.client_buffer) < 0) {
            free(c);
            close(fd);
            tcd_err("igtl: out of memory for a client");
            return;
        }
        tcd_tcp_client_setup(fd);
        c->fd = fd;
        c->id = ++g->next_id;
        c->peer = peer;
        c->pfd_index = -1;
        g->clients[g->nclients++] = c;
        tcd_info("igtl client %u (%s) connected (%d of %d)", c->id, who, g->nclients, g->max_clients);
    }
}

int64_t tcd_igtlout_deadline(const tcd_igtlout *g)
{
    int64_t t = INT64_MAX;
    for (int i = 0; g && g->interval_ns && i < g->nclients; i++) {
        const gclient *c = g->clients[i];
        /* backstop only: held-back transforms normally go out with the next frame */
        if (!c->dead && c->out.len && c->last_write_ns + 2 * g->interval_ns < t)
            t = c->last_write_ns + 2 * g->interval_ns;
    }
    return t;
}

void tcd_igtlout_dispatch(tcd_igtlout *g, const struct pollfd *pfd, int n, int64_t now_ns)
{
    for (int i = 0; i < g->nclients; i++) {
        gclient *c = g->clients[i];
        if (!c->dead && g->interval_ns && c->out.len && now_ns >= c->last_write_ns + 2 * g->interval_ns) {
            c->last_write_ns = now_ns;
            client_flush(c); /* transforms held back by igtl_interval */
        }
        int k = c->pfd_index;
        if (c->dead || k < 1 || k >= n || pfd[k].fd != c->fd || !pfd[k].revents)
            continue;
        if (pfd[k].revents & (POLLIN | POLLERR | POLLHUP))
            client_readable(c);
        if (!c->dead && (pfd[k].revents & POLLOUT))
            client_flush(c);
    }
    if (n >= 1 && (pfd[0].revents & POLLIN))
        accept_clients(g, now_ns);
    reap(g);
}

void tcd_igtlout_frame(tcd_igtlout *g, const tcw_pose *poses, int n)
{
    if (g->nclients == 0 || n <= 0)
        return;
    double from = tcd_units_metres(g->d->cal.units);
    if (from < 0) {
        if (!g->warned_units)
            tcd_warn("igtl: unknown calibration units '%s': taking them as inches", g->d->cal.units);
        g->warned_units = 1;
        from = 0.0254;
    }
    double scale = from / tcd_units_metres(g->d->cfg.igtl_units);
    size_t used = 0;
    for (int i = 0; i < n && i < TCD_BATCH_MAX; i++) {
        const tcw_pose *p = &poses[i];
        double R[9]; /* row-major */
        tc_q_to_mat(p->pose.q, R);
        /* Upper 3x4 column by column: R11 R21 R31 R12 R22 R32 R13 R23 R33 TX TY TZ. */
        float m[12];
        for (int col = 0; col < 3; col++)
            for (int row = 0; row < 3; row++)
                m[3 * col + row] = (float)R[3 * row + col];
        m[9] = (float)(p->pose.p.x * scale);
        m[10] = (float)(p->pose.p.y * scale);
        m[11] = (float)(p->pose.p.z * scale);
        int s = p->sensor >= 1 && p->sensor <= TCD_BATCH_MAX ? p->sensor : 1;
        size_t len;
        if (igw_transform_encode(g->frame + used, sizeof g->frame - used, g->names[s - 1], igw_timestamp(p->t_real_ns),
                                 m, &len) != IGW_OK)
            break;
        used += len;
    }
    for (int i = 0; i < g->nclients; i++) {
        gclient *c = g->clients[i];
        if (c->dead)
            continue;
        if (tcd_outq_put(&c->out, g->frame, used) < 0) {
            client_close(c, "disconnected: not reading (queue full)");
            continue;
        }
        c->transforms += (uint64_t)n;
        int64_t t = poses[0].t_mono_ns;
        if (!g->interval_ns || t - c->last_write_ns >= g->interval_ns) {
            c->last_write_ns = t;
            client_flush(c);
        }
    }
}
