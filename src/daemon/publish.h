/* publish — the two publishers' interface to the loop: the Unix stream socket
 * (publish_unix.c) and UDP subscriptions + multicast (publish_udp.c). Both take one encoded
 * frame (tcd_batch) and give every subscriber its copy with one write or datagram, never
 * blocking: a subscriber that cannot take it loses the messages (counted). */
#ifndef TCD_PUBLISH_H
#define TCD_PUBLISH_H

#include "daemon/batch.h"
#include "daemon/loop.h"

#include <poll.h>
#include <stddef.h>
#include <stdint.h>

/* ---- Unix stream socket ---- */
int tcd_unixpub_create(tcd_daemon *d, tcd_unixpub **out_pub, char *err, size_t errlen);
/* Before any listener opens: 0 if path is free (absent, or a socket nobody answers on:
 * *out_stale = 1, a crashed daemon's), -1 with err if another trackcald answers on it or
 * it is not a socket — so a second daemon says that, not "address in use" for UDP. */
int tcd_unixpub_check_free(const char *path, int *out_stale, char *err, size_t errlen);
/* Close every connection and remove the socket file. */
void tcd_unixpub_destroy(tcd_unixpub *pub);
/* Poll entries: fills at most max, returns how many; dispatch gets the same slice back. */
int tcd_unixpub_pollfds(tcd_unixpub *pub, struct pollfd *pfd, int max);
void tcd_unixpub_dispatch(tcd_unixpub *pub, const struct pollfd *pfd, int n, int64_t now_ns);
void tcd_unixpub_frame(tcd_unixpub *pub, const tcd_batch *b, int64_t now_ns);
void tcd_unixpub_status(tcd_unixpub *pub, int periodic, int64_t now_ns);
int tcd_unixpub_nclients(const tcd_unixpub *pub);
int tcd_unixpub_max_pollfds(const tcd_unixpub *pub);

/* ---- UDP ---- */
int tcd_udppub_create(tcd_daemon *d, tcd_udppub **out_pub, char *err, size_t errlen);
void tcd_udppub_destroy(tcd_udppub *pub);
int tcd_udppub_fd(const tcd_udppub *pub);
void tcd_udppub_readable(tcd_udppub *pub, int64_t now_ns);
void tcd_udppub_frame(tcd_udppub *pub, const tcd_batch *b, int64_t now_ns);
void tcd_udppub_status(tcd_udppub *pub, int periodic, int64_t now_ns);
/* Forget expired leases. */
void tcd_udppub_expire(tcd_udppub *pub, int64_t now_ns);
int64_t tcd_udppub_deadline(const tcd_udppub *pub);
int tcd_udppub_nsubscribers(const tcd_udppub *pub);

#endif
