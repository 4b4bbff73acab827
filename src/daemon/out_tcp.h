/* out_tcp — what the VRPN and OpenIGTLink servers share: an IPv4 TCP listener, the allowed-
 * peer rule, and a bounded per-client output queue written with nonblocking sends.
 *
 * These outputs never wait for a client: a frame is queued whole or the client is too slow
 * and is dropped by its owner (a TCP stream with a hole would desynchronise the peer's
 * parser, so unlike the native Unix socket there is no "drop a message, keep the client"). */
#ifndef TCD_OUT_TCP_H
#define TCD_OUT_TCP_H

#include "daemon/config.h"

#include <netinet/in.h>
#include <stddef.h>
#include <stdint.h>

typedef struct {
    uint8_t *buf;           /* ring: len bytes from buf[head], wrapping */
    size_t head, len, cap;
} tcd_outq;

int tcd_outq_init(tcd_outq *q, size_t cap);
void tcd_outq_fini(tcd_outq *q);
/* Queue n bytes whole; -1 (nothing queued) if they do not fit. */
int tcd_outq_put(tcd_outq *q, const uint8_t *src, size_t n);
/* Send what the socket takes now. 0 (all or part sent, or EAGAIN), or -1 with errno set
 * when the connection failed. */
int tcd_outq_flush(tcd_outq *q, int fd);

/* accept() refused for want of descriptors or memory (EMFILE, ENFILE, ENOBUFS, ENOMEM)
 * leaves the connection queued and the listener readable: a listener that polled on would
 * spin the loop. Such a listener rests for TCD_ACCEPT_REST_NS instead (every listener: TCP
 * and the Unix socket), with one warning per episode. */
#define TCD_ACCEPT_REST_NS (250 * 1000000LL)
typedef struct {
    int64_t until_ns;   /* not polled before this (monotonic) */
    int warned;         /* this episode was logged */
} tcd_accept_rest;
/* POLLIN, or 0 while resting. */
short tcd_accept_events(tcd_accept_rest *r);
/* After accept() failed with errno err: 1 if the listener now rests (logged once under
 * what), 0 for the harmless ones (EAGAIN, EINTR, a connection aborted before accept). */
int tcd_accept_failed(tcd_accept_rest *r, int err, const char *what, int64_t now_ns);
/* After an accept() that worked: the episode, if any, is over. */
void tcd_accept_ok(tcd_accept_rest *r, const char *what);

/* Nonblocking, close-on-exec listener on host:port (IPv4, SO_REUSEADDR). */
int tcd_tcp_listen(const char *host, int port, int *out_fd, char *err, size_t errlen);
/* A new client socket: TCP_NODELAY (one write per frame, send it now) and a fixed 64 KiB
 * kernel send buffer, so that a client that stops reading fills our bounded queue within
 * about a second instead of hiding behind megabytes of autotuned kernel buffer. */
void tcd_tcp_client_setup(int fd);
/* Loopback, or inside the configured allow list ([udp] allow). */
int tcd_peer_allowed(const tcd_config *cfg, const struct sockaddr_in *a);
/* "a.b.c.d:port" */
void tcd_peer_name(const struct sockaddr_in *a, char *buf, size_t len);

#endif
