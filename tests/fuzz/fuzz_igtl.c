/*
 * fuzz_igtl — the OpenIGTLink wire codec (src/proto/igtl_wire.h) on hostile client
 * bytes: message headers and TRANSFORM bodies.
 *
 * Invariants: a header that decodes has terminated type and device strings, version
 * 1..3 and a body within the limit, and re-encodes (when its device name is usable) to
 * a header that decodes to the same fields; a TRANSFORM body accepted by
 * igw_transform_decode has the CRC-64 of the header, checked with an independent
 * bitwise CRC-64/ECMA-182, and re-encodes to a message that decodes to the same bits.
 * Each TRANSFORM is also decoded with its header CRC fixed up, so mutations reach the
 * body checks behind the checksum.
 */
#include "fuzz_common.h"

#include "proto/igtl_wire.h"

static uint64_t crc64_bitwise(const uint8_t *p, size_t n)
{
    uint64_t crc = 0;
    for (size_t i = 0; i < n; i++) {
        crc ^= (uint64_t)p[i] << 56;
        for (int k = 0; k < 8; k++)
            crc = (crc & (1ull << 63)) ? (crc << 1) ^ 0x42F0E1EBA9EA3693ull : crc << 1;
    }
    return crc;
}

static void check_transform(const igw_header *h, const uint8_t *body, size_t blen, uint64_t crc)
{
    float m[12];
    int rc = igw_transform_decode(body, blen, crc, m);
    FUZZ_CHECK(rc == IGW_OK || rc == IGW_ERR_LENGTH || rc == IGW_ERR_CRC);
    if (rc != IGW_OK)
        return;
    FUZZ_CHECK(blen == IGW_TRANSFORM_BODY_LEN);
    FUZZ_CHECK(crc64_bitwise(body, blen) == crc);
    if (!igw_device_name_ok(h->device))
        return;
    uint8_t msg[IGW_TRANSFORM_MSG_LEN];
    size_t n = 0;
    FUZZ_CHECK(igw_transform_encode(msg, sizeof msg, h->device, h->timestamp, m, &n) == IGW_OK);
    FUZZ_CHECK(n == IGW_TRANSFORM_MSG_LEN);
    igw_header h2;
    FUZZ_CHECK(igw_header_decode(msg, n, IGW_MAX_IN_BODY, &h2) == IGW_OK);
    FUZZ_CHECK(strcmp(h2.type, "TRANSFORM") == 0 && strcmp(h2.device, h->device) == 0);
    float m2[12];
    FUZZ_CHECK(igw_transform_decode(msg + IGW_HEADER_LEN, n - IGW_HEADER_LEN, h2.crc, m2) == IGW_OK);
    FUZZ_CHECK(memcmp(m, m2, sizeof m) == 0);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    uint8_t *buf = (uint8_t *)fuzz_dup(data, size);
    size_t off = 0;
    while (off < size) {
        igw_header h;
        int rc = igw_header_decode(buf + off, size - off, IGW_MAX_IN_BODY, &h);
        FUZZ_CHECK(igw_strerror(rc) != NULL);
        if (rc != IGW_OK) {
            FUZZ_CHECK(rc == IGW_NEED_MORE || rc == IGW_ERR_HEADER || rc == IGW_ERR_LENGTH);
            if (rc == IGW_NEED_MORE)
                FUZZ_CHECK(size - off < IGW_HEADER_LEN);
            break;
        }
        FUZZ_CHECK(h.version >= 1 && h.version <= 3);
        FUZZ_CHECK(fuzz_terminated(h.type, sizeof h.type) && h.type[0] != '\0');
        FUZZ_CHECK(fuzz_terminated(h.device, sizeof h.device));
        FUZZ_CHECK(h.body_size <= IGW_MAX_IN_BODY);
        if (igw_device_name_ok(h.device)) {
            uint8_t hb[IGW_HEADER_LEN];
            FUZZ_CHECK(igw_header_encode(hb, sizeof hb, h.type, h.device, h.timestamp, h.body_size, h.crc) == IGW_OK);
            igw_header h2;
            FUZZ_CHECK(igw_header_decode(hb, sizeof hb, IGW_MAX_IN_BODY, &h2) == IGW_OK);
            FUZZ_CHECK(strcmp(h2.type, h.type) == 0 && strcmp(h2.device, h.device) == 0 &&
                       h2.timestamp == h.timestamp && h2.body_size == h.body_size && h2.crc == h.crc);
            FUZZ_CHECK(h2.version == 1);
        }
        size_t avail = size - off - IGW_HEADER_LEN;
        if (h.body_size > avail)
            break; /* a stream reader waits for the rest */
        const uint8_t *body = buf + off + IGW_HEADER_LEN;
        if (strcmp(h.type, "TRANSFORM") == 0) {
            check_transform(&h, body, (size_t)h.body_size, h.crc);
            check_transform(&h, body, (size_t)h.body_size, crc64_bitwise(body, (size_t)h.body_size));
        }
        off += IGW_HEADER_LEN + (size_t)h.body_size;
    }
    free(buf);
    return 0;
}
