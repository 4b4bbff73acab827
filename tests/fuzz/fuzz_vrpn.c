/*
 * fuzz_vrpn — the VRPN wire codec (src/proto/vrpn_wire.h) on hostile client bytes:
 * the 24-byte cookie, the message stream (vrw_next_message), sender/type/UDP
 * descriptions, Pos_Quat payloads and the UDP "lob" connection request.
 *
 * Invariants: the stream walk consumes whole padded messages inside the buffer and
 * stops on NEED_MORE / ERR_LENGTH as documented; a description that parses has a
 * terminated name of at most VRW_NAME_MAX bytes and re-encodes to a message that
 * parses to the same name; a Pos_Quat payload that decodes re-encodes and decodes to
 * the same bits; a lob that parses has a host of letters, digits and '.' and a port
 * 1024..65535.
 */
#include "fuzz_common.h"

#include "proto/vrpn_wire.h"

#include <ctype.h>

static void check_description(const vrw_header *h, const uint8_t *p, size_t plen)
{
    char name[VRW_NAME_MAX + 1];
    if (vrw_parse_description(p, plen, name, sizeof name) != VRW_OK)
        return;
    FUZZ_CHECK(fuzz_terminated(name, sizeof name));
    uint8_t buf[256];
    size_t n = 0;
    int rc = vrw_encode_description(buf, sizeof buf, h->type, h->sender, name, h->sec, h->usec, &n);
    FUZZ_CHECK(rc == VRW_OK);
    vrw_header h2;
    const uint8_t *p2;
    size_t used;
    FUZZ_CHECK(vrw_next_message(buf, n, VRW_MAX_IN_PAYLOAD, &h2, &p2, &used) == VRW_OK && used == n);
    FUZZ_CHECK(h2.type == h->type && h2.sender == h->sender);
    char again[VRW_NAME_MAX + 1];
    FUZZ_CHECK(vrw_parse_description(p2, h2.len - VRW_HEADER_LEN, again, sizeof again) == VRW_OK);
    FUZZ_CHECK(strcmp(name, again) == 0);
}

static void check_pos_quat(const vrw_header *h, const uint8_t *p, size_t plen)
{
    vrw_pos_quat pq;
    if (vrw_decode_pos_quat(p, plen, &pq) != VRW_OK)
        return;
    uint8_t buf[VRW_POS_QUAT_MSG_LEN + 8];
    size_t n = 0;
    int rc = vrw_encode_pos_quat(buf, sizeof buf, h->sender, h->type, h->sec, h->usec, h->seq, &pq, &n);
    if (rc != VRW_OK)
        return; /* the encoder may refuse values the decoder passes on (e.g. NaN) */
    vrw_header h2;
    const uint8_t *p2;
    size_t used;
    FUZZ_CHECK(vrw_next_message(buf, n, VRW_MAX_IN_PAYLOAD, &h2, &p2, &used) == VRW_OK && used == n);
    vrw_pos_quat back;
    FUZZ_CHECK(vrw_decode_pos_quat(p2, h2.len - VRW_HEADER_LEN, &back) == VRW_OK);
    FUZZ_CHECK(back.sensor == pq.sensor && memcmp(back.pos, pq.pos, sizeof pq.pos) == 0 &&
               memcmp(back.quat, pq.quat, sizeof pq.quat) == 0);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    uint8_t *buf = (uint8_t *)fuzz_dup(data, size);
    size_t off = 0;
    if (size >= VRW_COOKIE_LEN) {
        int rc = vrw_cookie_check(buf);
        FUZZ_CHECK(rc == VRW_OK || rc == VRW_MINOR_VERSION || rc == VRW_ERR_COOKIE);
        FUZZ_CHECK(vrw_strerror(rc) != NULL);
        if (rc != VRW_ERR_COOKIE)
            off = VRW_COOKIE_LEN; /* a session: messages follow the cookie */
    }
    int guard = 0;
    while (off < size) {
        vrw_header h;
        const uint8_t *p = NULL;
        size_t used = 0;
        int rc = vrw_next_message(buf + off, size - off, VRW_MAX_IN_PAYLOAD, &h, &p, &used);
        FUZZ_CHECK(rc == VRW_OK || rc == VRW_NEED_MORE || rc == VRW_ERR_LENGTH);
        if (rc != VRW_OK)
            break;
        FUZZ_CHECK(h.len >= VRW_HEADER_LEN && h.len - VRW_HEADER_LEN <= VRW_MAX_IN_PAYLOAD);
        FUZZ_CHECK(used >= h.len && used <= size - off && used == vrw_msg_size(h.len - VRW_HEADER_LEN));
        FUZZ_CHECK(p == buf + off + VRW_HEADER_LEN);
        size_t plen = h.len - VRW_HEADER_LEN;
        if (h.type == VRW_SENDER_DESCRIPTION || h.type == VRW_TYPE_DESCRIPTION) {
            check_description(&h, p, plen);
        } else if (h.type == VRW_UDP_DESCRIPTION) {
            uint32_t ip;
            uint16_t port;
            (void)vrw_parse_udp_description(&h, p, plen, &ip, &port);
        } else {
            check_pos_quat(&h, p, plen);
        }
        off += used;
        FUZZ_CHECK(++guard <= (int)(size / VRW_HEADER_LEN) + 1);
    }

    char host[64];
    uint16_t port = 0;
    if (vrw_parse_lob(buf, size, host, sizeof host, &port) == VRW_OK) {
        FUZZ_CHECK(fuzz_terminated(host, sizeof host) && host[0] != '\0');
        for (const char *c = host; *c; c++)
            FUZZ_CHECK(isalnum((unsigned char)*c) || *c == '.');
        FUZZ_CHECK(port >= 1024);
    }
    free(buf);
    return 0;
}
