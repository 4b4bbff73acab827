/* publish_udp — UDP subscriptions (SUBSCRIBE → CHALLENGE cookie → CONFIRM → lease) and
 * optional multicast output.
 *
 * Before a peer has echoed a cookie we keep no state for it and answer at most one datagram,
 * never larger than the one received (CHALLENGE 28 bytes < SUBSCRIBE 44), rate-limited in
 * total, so the daemon cannot be used as a reflector. Non-loopback peers must be inside a
 * configured allowed network. */
#include "daemon/control.h"
#include "daemon/log.h"
#include "daemon/publish.h"

#include <arpa/inet.h>
#include <errno.h>
#include <netinet/in.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/random.h>
#include <sys/socket.h>
#include <unistd.h>

#define CHALLENGES_PER_S 100
#define LEASE_DEFAULT_MS 5000
#define LEASE_MIN_MS 1000

typedef struct {
    struct sockaddr_in addr;
    uint64_t nonce;
    uint64_t cookie;
    uint32_t options;
    uint32_t seq;
    uint64_t lost;
    int64_t expires_ns;
} usub;

struct tcd_udppub {
    tcd_daemon *d;
    int fd;
    int mfd;                   /* multicast sender, -1 = none */
    struct sockaddr_in mgroup;
    uint32_t mseq;
    uint8_t key[TCW_COOKIE_KEY_LEN];
    usub *subs;
    int nsubs, max_subs;
    uint32_t max_lease_ms;
    uint32_t anon_seq;         /* seq of replies to peers that are not subscribed */
    int64_t bucket_t_ns;       /* CHALLENGE rate limit: token bucket */
    double bucket;
    uint64_t challenges_dropped;
};

static int is_loopback(const struct sockaddr_in *a) { return (ntohl(a->sin_addr.s_addr) >> 24) == 127; }

static int peer_allowed(const tcd_udppub *pub, const struct sockaddr_in *a)
{
    return is_loopback(a) || tcd_cidr_match(pub->d->cfg.allow, pub->d->cfg.nallow, ntohl(a->sin_addr.s_addr));
}

static uint64_t slot_of(int64_t now_ns) { return (uint64_t)(now_ns / 1000000000) / TCW_COOKIE_SLOT_S; }

static uint64_t cookie_for(const tcd_udppub *pub, const struct sockaddr_in *a, int64_t now_ns)
{
    return tcw_cookie(pub->key, (const uint8_t *)&a->sin_addr.s_addr, 4, ntohs(a->sin_port), slot_of(now_ns));
}

static int cookie_ok(const tcd_udppub *pub, const struct sockaddr_in *a, int64_t now_ns, uint64_t cookie)
{
    return tcw_cookie_check(pub->key, (const uint8_t *)&a->sin_addr.s_addr, 4, ntohs(a->sin_port),
                            slot_of(now_ns), cookie);
}

static usub *find_sub(tcd_udppub *pub, const struct sockaddr_in *a)
{
    for (int i = 0; i < pub->nsubs; i++)
        if (pub->subs[i].addr.sin_addr.s_addr == a->sin_addr.s_addr && pub->subs[i].addr.sin_port == a->sin_port)
            return &pub->subs[i];
    return NULL;
}

static void remove_sub(tcd_udppub *pub, usub *s)
{
    *s = pub->subs[--pub->nsubs];
}

static void peer_name(const struct sockaddr_in *a, char *buf, size_t len)
{
    char ip[INET_ADDRSTRLEN] = "?";
    inet_ntop(AF_INET, &a->sin_addr, ip, sizeof ip);
    snprintf(buf, len, "%s:%u", ip, ntohs(a->sin_port));
}

/* Encode and send one datagram of msgs; STATUS gets the peer's loss count. */
static void send_msgs(tcd_udppub *pub, const struct sockaddr_in *to, tcw_msg *msgs, int n, uint32_t *seq,
                      uint64_t lost, size_t max_len)
{
    uint8_t buf[TCW_MAX_DGRAM];
    size_t used = 0;
    for (int i = 0; i < n; i++) {
        if (msgs[i].type == TCW_STATUS)
            msgs[i].u.status.msgs_lost = lost;
        msgs[i].seq = *seq;
        size_t len;
        if (tcw_encode(&msgs[i], buf + used, (max_len < sizeof buf ? max_len : sizeof buf) - used, &len) != TCW_OK)
            break;
        used += len;
        (*seq)++;
    }
    if (used && sendto(pub->fd, buf, used, MSG_DONTWAIT, (const struct sockaddr *)to, sizeof *to) < 0)
        tcd_debug("udp send: %s", strerror(errno));
}

static int challenge_allowed(tcd_udppub *pub, int64_t now_ns)
{
    double dt = (double)(now_ns - pub->bucket_t_ns) * 1e-9;
    pub->bucket_t_ns = now_ns;
    pub->bucket += dt * CHALLENGES_PER_S;
    if (pub->bucket > CHALLENGES_PER_S)
        pub->bucket = CHALLENGES_PER_S;
    if (pub->bucket < 1) {
        pub->challenges_dropped++;
        return 0;
    }
    pub->bucket -= 1;
    return 1;
}

static void send_challenge(tcd_udppub *pub, const struct sockaddr_in *to, uint64_t nonce, size_t req_len,
                           int64_t now_ns)
{
    if (!challenge_allowed(pub, now_ns))
        return;
    tcw_msg m;
    tcw_msg_init(&m, TCW_CHALLENGE, 0);
    m.u.challenge.nonce = nonce;
    m.u.challenge.cookie = cookie_for(pub, to, now_ns);
    send_msgs(pub, to, &m, 1, &pub->anon_seq, 0, req_len); /* never larger than the request */
}

int tcd_udppub_create(tcd_daemon *d, tcd_udppub **out_pub, char *err, size_t errlen)
{
    const tcd_config *cfg = &d->cfg;
    tcd_udppub *pub = calloc(1, sizeof *pub);
    if (!pub) {
        snprintf(err, errlen, "out of memory");
        return -1;
    }
    pub->d = d;
    pub->fd = -1;
    pub->mfd = -1;
    pub->max_subs = cfg->udp_max_subscribers;
    pub->max_lease_ms = (uint32_t)(cfg->udp_lease * 1000);
    pub->subs = calloc((size_t)pub->max_subs, sizeof *pub->subs);
    pub->bucket = CHALLENGES_PER_S;
    pub->bucket_t_ns = tcd_now_mono();
    if (!pub->subs) {
        snprintf(err, errlen, "out of memory");
        goto fail;
    }
    if (getrandom(pub->key, sizeof pub->key, 0) != (ssize_t)sizeof pub->key) {
        snprintf(err, errlen, "getrandom: %s", strerror(errno));
        goto fail;
    }
    if (cfg->udp_host[0]) {
        struct sockaddr_in sa;
        memset(&sa, 0, sizeof sa);
        sa.sin_family = AF_INET;
        sa.sin_port = htons((uint16_t)cfg->udp_port);
        if (inet_pton(AF_INET, cfg->udp_host, &sa.sin_addr) != 1) {
            snprintf(err, errlen, "udp: bad address %s", cfg->udp_host);
            goto fail;
        }
        pub->fd = socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
        if (pub->fd < 0 || bind(pub->fd, (struct sockaddr *)&sa, sizeof sa) < 0) {
            snprintf(err, errlen, "udp: bind %s:%d: %s", cfg->udp_host, cfg->udp_port, strerror(errno));
            goto fail;
        }
        if (!is_loopback(&sa) && cfg->nallow == 0)
            tcd_warn("udp: listening on %s:%d but no allowed networks: only loopback peers can subscribe",
                     cfg->udp_host, cfg->udp_port);
    }
    if (cfg->multicast_group[0]) {
        memset(&pub->mgroup, 0, sizeof pub->mgroup);
        pub->mgroup.sin_family = AF_INET;
        pub->mgroup.sin_port = htons((uint16_t)cfg->multicast_port);
        inet_pton(AF_INET, cfg->multicast_group, &pub->mgroup.sin_addr);
        pub->mfd = socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
        unsigned char ttl = (unsigned char)cfg->multicast_ttl;
        if (pub->mfd < 0 || setsockopt(pub->mfd, IPPROTO_IP, IP_MULTICAST_TTL, &ttl, sizeof ttl) < 0) {
            snprintf(err, errlen, "multicast socket: %s", strerror(errno));
            goto fail;
        }
    }
    *out_pub = pub;
    return 0;
fail:
    tcd_udppub_destroy(pub);
    return -1;
}

void tcd_udppub_destroy(tcd_udppub *pub)
{
    if (!pub)
        return;
    if (pub->fd >= 0)
        close(pub->fd);
    if (pub->mfd >= 0)
        close(pub->mfd);
    free(pub->subs);
    free(pub);
}

int tcd_udppub_fd(const tcd_udppub *pub) { return pub ? pub->fd : -1; }
int tcd_udppub_nsubscribers(const tcd_udppub *pub) { return pub ? pub->nsubs : 0; }

static uint32_t grant_lease(const tcd_udppub *pub, uint32_t req)
{
    uint32_t l = req ? req : LEASE_DEFAULT_MS;
    if (l < LEASE_MIN_MS)
        l = LEASE_MIN_MS;
    if (l > pub->max_lease_ms)
        l = pub->max_lease_ms;
    return l;
}

static void on_confirm(tcd_udppub *pub, const struct sockaddr_in *from, const tcw_msg *m, size_t dgram_len,
                       int64_t now_ns)
{
    const tcw_subscribe_confirm *c = &m->u.confirm;
    if (!cookie_ok(pub, from, now_ns, c->cookie)) {
        send_challenge(pub, from, c->nonce, dgram_len, now_ns);
        return;
    }
    usub *s = find_sub(pub, from);
    int fresh = 0;
    if (!s) {
        if (pub->nsubs == pub->max_subs) {
            tcw_msg e;
            tcd_control_error(&e, m, TCW_E_FULL, "full");
            send_msgs(pub, from, &e, 1, &pub->anon_seq, 0, TCW_MAX_DGRAM);
            return;
        }
        s = &pub->subs[pub->nsubs++];
        memset(s, 0, sizeof *s);
        s->addr = *from;
        fresh = 1;
    }
    uint32_t lease = grant_lease(pub, c->lease_ms);
    s->nonce = c->nonce;
    s->cookie = c->cookie;
    s->options = c->options & (TCW_OPT_RAW | TCW_OPT_STATUS);
    s->expires_ns = now_ns + (int64_t)lease * 1000000;
    tcw_msg r[2];
    tcw_msg_init(&r[0], TCW_SUBSCRIBED, 0);
    r[0].u.subscribed.lease_ms = lease;
    r[0].u.subscribed.options = s->options;
    r[0].u.subscribed.nonce = c->nonce;
    int n = 1;
    if (fresh) {
        tcw_msg_init(&r[1], TCW_STATUS, 0);
        tcd_daemon_status(pub->d, &r[1].u.status);
        n = 2;
        char who[48];
        peer_name(from, who, sizeof who);
        tcd_info("udp subscriber %s added (lease %u ms, %d of %d)", who, lease, pub->nsubs, pub->max_subs);
    }
    send_msgs(pub, from, r, n, &s->seq, s->lost, TCW_MAX_DGRAM);
}

static void on_message(tcd_udppub *pub, const struct sockaddr_in *from, const tcw_msg *m, size_t dgram_len,
                       int *answered, int64_t now_ns)
{
    switch (m->type) {
    case TCW_SUBSCRIBE:
        if (!*answered) {
            send_challenge(pub, from, m->u.subscribe.nonce, dgram_len, now_ns);
            *answered = 1;
        }
        return;
    case TCW_SUBSCRIBE_CONFIRM:
        if (!*answered) {
            on_confirm(pub, from, m, dgram_len, now_ns);
            *answered = 1;
        }
        return;
    case TCW_UNSUBSCRIBE: {
        usub *s = find_sub(pub, from);
        if (s && (m->u.unsubscribe.cookie == s->cookie || cookie_ok(pub, from, now_ns, m->u.unsubscribe.cookie))) {
            char who[48];
            peer_name(from, who, sizeof who);
            tcd_info("udp subscriber %s left", who);
            remove_sub(pub, s);
        }
        return;
    }
    default:
        break;
    }
    if (tcd_control_is_command(m->type) && is_loopback(from) && pub->d->cfg.udp_control) {
        tcd_replies r;
        tcd_control_handle(pub->d, m, 1, &r);
        usub *s = find_sub(pub, from);
        send_msgs(pub, from, r.msg, r.n, s ? &s->seq : &pub->anon_seq, s ? s->lost : 0, TCW_MAX_DGRAM);
    }
    /* everything else (client-only types, control from elsewhere): dropped silently */
}

void tcd_udppub_readable(tcd_udppub *pub, int64_t now_ns)
{
    for (int budget = 0; budget < 64; budget++) {
        uint8_t buf[TCW_MAX_MSG_LEN];
        struct sockaddr_in from;
        socklen_t fl = sizeof from;
        ssize_t r = recvfrom(pub->fd, buf, sizeof buf, MSG_DONTWAIT, (struct sockaddr *)&from, &fl);
        if (r < 0)
            return; /* EAGAIN, or an ICMP error from a vanished peer */
        if (fl < sizeof from || from.sin_family != AF_INET || !peer_allowed(pub, &from))
            continue;
        size_t off = 0;
        int answered = 0;
        while (off < (size_t)r) {
            tcw_msg m;
            size_t used = 0;
            int rc = tcw_decode(buf + off, (size_t)r - off, &m, &used);
            if (rc == TCW_OK)
                on_message(pub, &from, &m, (size_t)r, &answered, now_ns);
            else if (rc == TCW_ERR_VERSION && !answered) {
                /* Answer in our version, within the request's size. */
                tcw_msg e;
                tcd_control_error(&e, &m, TCW_E_BAD_VERSION, "");
                send_msgs(pub, &from, &e, 1, &pub->anon_seq, 0, (size_t)r);
                answered = 1;
            }
            if (used == 0)
                break; /* truncated or bad length: the rest of the datagram is unusable */
            off += used;
        }
    }
}

/* Send one frame to one peer in as few datagrams as fit. */
static uint64_t send_frame(int fd, const struct sockaddr_in *to, const tcd_batch *b, int v, uint32_t *seq)
{
    uint8_t dgram[TCW_MAX_DGRAM];
    uint64_t lost = 0;
    int i = 0;
    while (i < b->n) {
        int k = 0;
        while (i + k < b->n && tcd_batch_bytes(b, v, i, k + 1) <= sizeof dgram)
            k++;
        size_t len = tcd_batch_copy(b, v, i, k, dgram, sizeof dgram, seq);
        if (sendto(fd, dgram, len, MSG_DONTWAIT, (const struct sockaddr *)to, sizeof *to) < 0)
            lost += (uint64_t)k;
        i += k;
    }
    return lost;
}

void tcd_udppub_frame(tcd_udppub *pub, const tcd_batch *b, int64_t now_ns)
{
    tcd_udppub_expire(pub, now_ns);
    for (int i = 0; i < pub->nsubs; i++) {
        usub *s = &pub->subs[i];
        s->lost += send_frame(pub->fd, &s->addr, b, (s->options & TCW_OPT_RAW) ? TCD_BATCH_RAW : TCD_BATCH_PLAIN,
                              &s->seq);
    }
    if (pub->mfd >= 0)
        send_frame(pub->mfd, &pub->mgroup, b, pub->d->cfg.publish_raw ? TCD_BATCH_RAW : TCD_BATCH_PLAIN,
                   &pub->mseq);
}

void tcd_udppub_status(tcd_udppub *pub, int periodic, int64_t now_ns)
{
    tcd_udppub_expire(pub, now_ns);
    tcw_msg m;
    for (int i = 0; i < pub->nsubs; i++) {
        usub *s = &pub->subs[i];
        if (periodic && !(s->options & TCW_OPT_STATUS))
            continue;
        tcw_msg_init(&m, TCW_STATUS, 0);
        tcd_daemon_status(pub->d, &m.u.status);
        send_msgs(pub, &s->addr, &m, 1, &s->seq, s->lost, TCW_MAX_DGRAM);
    }
    if (pub->mfd >= 0) {
        uint8_t buf[TCW_MAX_DGRAM];
        size_t len;
        tcw_msg_init(&m, TCW_STATUS, pub->mseq);
        tcd_daemon_status(pub->d, &m.u.status);
        if (tcw_encode(&m, buf, sizeof buf, &len) == TCW_OK) {
            pub->mseq++;
            sendto(pub->mfd, buf, len, MSG_DONTWAIT, (const struct sockaddr *)&pub->mgroup, sizeof pub->mgroup);
        }
    }
}

void tcd_udppub_expire(tcd_udppub *pub, int64_t now_ns)
{
    for (int i = 0; i < pub->nsubs;) {
        if (pub->subs[i].expires_ns <= now_ns) {
            char who[48];
            peer_name(&pub->subs[i].addr, who, sizeof who);
            tcd_info("udp subscriber %s: lease expired", who);
            remove_sub(pub, &pub->subs[i]);
        } else {
            i++;
        }
    }
}

int64_t tcd_udppub_deadline(const tcd_udppub *pub)
{
    int64_t t = INT64_MAX;
    for (int i = 0; pub && i < pub->nsubs; i++)
        if (pub->subs[i].expires_ns < t)
            t = pub->subs[i].expires_ns;
    return t;
}
