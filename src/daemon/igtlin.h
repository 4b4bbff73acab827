/* igtlin — what an OpenIGTLink client sends the daemon's TRANSFORM server, as a pure
 * reader: every message header is decoded and checked (a header that does not decode
 * means the bytes are not OpenIGTLink, and the stream cannot be resynchronised), bodies
 * are skipped unread — requests (GET_TRANSFORM, STT_TDATA, ...) change nothing, every
 * client gets the stream. Bytes in, headers out; no I/O, no allocation, fuzzed
 * (fuzz_igtlin) apart from the sockets of out_igtl. */
#ifndef TCD_IGTLIN_H
#define TCD_IGTLIN_H

#include "proto/igtl_wire.h"

#include <stddef.h>
#include <stdint.h>

typedef struct {
    uint8_t hdr[IGW_HEADER_LEN]; /* the header being read */
    size_t hdr_len;
    uint64_t skip;               /* body bytes still to discard */
    uint64_t messages;           /* headers read so far */
    int error;                   /* 0, or the igw_header_decode error that ended the stream */
} tcd_igtlin;

void tcd_igtlin_init(tcd_igtlin *r);
/* Consume bytes; each header completed is passed to on_header (may be NULL) before its
 * body is skipped. Returns 0, or -1 once a header fails to decode (r->error says why;
 * later calls return -1 and take nothing). */
int tcd_igtlin_feed(tcd_igtlin *r, const uint8_t *b, size_t n,
                    void (*on_header)(void *ctx, const igw_header *h), void *ctx);

#endif
