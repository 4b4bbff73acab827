/* out_tcp — TCP listener, allow rule and bounded output queue for the foreign outputs;
 * the resting rule for every listener. */
#include "daemon/out_tcp.h"

#include "daemon/log.h"
#include "daemon/loop.h"

#include <arpa/inet.h>
#include <errno.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/uio.h>
#include <unistd.h>

int tcd_outq_init(tcd_outq *q, size_t cap)
{
    q->buf = malloc(cap);
    q->head = q->len = 0;
    q->cap = q->buf ? cap : 0;
    return q->buf ? 0 : -1;
}

void tcd_outq_fini(tcd_outq *q)
{
    free(q->buf);
    q->buf = NULL;
    q->cap = q->len = q->head = 0;
}

int tcd_outq_put(tcd_outq *q, const uint8_t *src, size_t n)
{
    if (n > q->cap - q->len)
        return -1;
    size_t tail = (q->head + q->len) % q->cap;
    size_t first = n < q->cap - tail ? n : q->cap - tail;
    memcpy(q->buf + tail, src, first);
    memcpy(q->buf, src + first, n - first);
    q->len += n;
    return 0;
}

int tcd_outq_flush(tcd_outq *q, int fd)
{
    while (q->len > 0) {
        struct iovec iov[2];
        size_t first = q->cap - q->head;
        if (first > q->len)
            first = q->len;
        iov[0].iov_base = q->buf + q->head;
        iov[0].iov_len = first;
        iov[1].iov_base = q->buf;
        iov[1].iov_len = q->len - first;
        struct msghdr mh;
        memset(&mh, 0, sizeof mh);
        mh.msg_iov = iov;
        mh.msg_iovlen = iov[1].iov_len ? 2 : 1;
        ssize_t w = sendmsg(fd, &mh, MSG_NOSIGNAL | MSG_DONTWAIT);
        if (w < 0) {
            if (errno == EINTR)
                continue;
            if (errno == EAGAIN || errno == EWOULDBLOCK)
                return 0;
            return -1;
        }
        q->head = (q->head + (size_t)w) % q->cap;
        q->len -= (size_t)w;
    }
    q->head = 0;
    return 0;
}

int tcd_tcp_listen(const char *host, int port, int *out_fd, char *err, size_t errlen)
{
    struct sockaddr_in sa;
    memset(&sa, 0, sizeof sa);
    sa.sin_family = AF_INET;
    sa.sin_port = htons((uint16_t)port);
    if (inet_pton(AF_INET, host, &sa.sin_addr) != 1) {
        snprintf(err, errlen, "bad address %s", host);
        return -1;
    }
    int fd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
    int one = 1;
    if (fd < 0 || setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one) < 0 ||
        bind(fd, (struct sockaddr *)&sa, sizeof sa) < 0 || listen(fd, 16) < 0) {
        snprintf(err, errlen, "tcp %s:%d: %s", host, port, strerror(errno));
        if (fd >= 0)
            close(fd);
        return -1;
    }
    *out_fd = fd;
    return 0;
}

void tcd_tcp_client_setup(int fd)
{
    int one = 1, sndbuf = 64 * 1024;
    setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    setsockopt(fd, SOL_SOCKET, SO_SNDBUF, &sndbuf, sizeof sndbuf);
}

int tcd_peer_allowed(const tcd_config *cfg, const struct sockaddr_in *a)
{
    uint32_t ip = ntohl(a->sin_addr.s_addr);
    return (ip >> 24) == 127 || tcd_cidr_match(cfg->allow, cfg->nallow, ip);
}

void tcd_peer_name(const struct sockaddr_in *a, char *buf, size_t len)
{
    char ip[INET_ADDRSTRLEN] = "?";
    inet_ntop(AF_INET, &a->sin_addr, ip, sizeof ip);
    snprintf(buf, len, "%s:%u", ip, ntohs(a->sin_port));
}

short tcd_accept_events(tcd_accept_rest *r)
{
    if (r->until_ns && tcd_now_mono() < r->until_ns)
        return 0;
    r->until_ns = 0;
    return POLLIN;
}

int tcd_accept_failed(tcd_accept_rest *r, int err, const char *what, int64_t now_ns)
{
    if (err != EMFILE && err != ENFILE && err != ENOBUFS && err != ENOMEM)
        return 0;
    r->until_ns = now_ns + TCD_ACCEPT_REST_NS;
    if (!r->warned)
        tcd_warn("%s: cannot accept connections: %s (retrying every %d ms)", what, strerror(err),
                 (int)(TCD_ACCEPT_REST_NS / 1000000));
    r->warned = 1;
    return 1;
}

void tcd_accept_ok(tcd_accept_rest *r, const char *what)
{
    if (r->warned)
        tcd_notice("%s: accepting connections again", what);
    r->warned = 0;
}
