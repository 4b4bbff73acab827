/* igtl_wire — OpenIGTLink version-1 framing and the TRANSFORM message, plus the CRC-64
 * (ECMA-182) every header carries. Pure functions on bytes (no I/O, no allocation) so they
 * can be unit-tested and fuzzed; all numbers on the wire are big-endian.
 * Facts: /work/shared/reference/openigtlink.md. */
#ifndef IGW_WIRE_H
#define IGW_WIRE_H

#include <stddef.h>
#include <stdint.h>

#define IGW_DEFAULT_PORT 18944
#define IGW_HEADER_LEN 58
#define IGW_TYPE_LEN 12
#define IGW_DEVICE_LEN 20            /* a name may use all 20 bytes (no NUL then) */
#define IGW_TRANSFORM_BODY_LEN 48
#define IGW_TRANSFORM_MSG_LEN (IGW_HEADER_LEN + IGW_TRANSFORM_BODY_LEN)
#define IGW_MAX_IN_BODY (16u * 1024 * 1024) /* larger bodies from a client: garbage */

enum {
    IGW_OK = 0,
    IGW_NEED_MORE = 1,
    IGW_ERR_SPACE = -1,
    IGW_ERR_ARG = -2,
    IGW_ERR_HEADER = -3,   /* version, type name or device name not plausible */
    IGW_ERR_LENGTH = -4,   /* body size over our limit / wrong for the type */
    IGW_ERR_CRC = -5,
};

typedef struct {
    uint16_t version;
    char type[IGW_TYPE_LEN + 1];     /* NUL-terminated copies */
    char device[IGW_DEVICE_LEN + 1];
    uint64_t timestamp;              /* seconds << 32 | fraction */
    uint64_t body_size;
    uint64_t crc;
} igw_header;

const char *igw_strerror(int rc);

/* CRC-64 ECMA-182 (poly 0x42F0E1EBA9EA3693, init 0, no reflection, no final xor); pass 0
 * as crc to start, or a previous result to continue. */
uint64_t igw_crc64(const uint8_t *data, size_t len, uint64_t crc);

/* CLOCK_REALTIME nanoseconds -> seconds << 32 | fraction of a second in 1/2^32. */
uint64_t igw_timestamp(int64_t real_ns);

/* A device name usable on the wire: 1..20 printable ASCII bytes. */
int igw_device_name_ok(const char *name);

/* 58 header bytes at buf (version 1). */
int igw_header_encode(uint8_t *buf, size_t cap, const char *type, const char *device, uint64_t timestamp,
                      uint64_t body_size, uint64_t crc);
/* Header at buf[0..len): IGW_OK, IGW_NEED_MORE (len < 58), IGW_ERR_HEADER (version not 1..3,
 * type empty/unprintable/not NUL-padded, device unprintable) or IGW_ERR_LENGTH (body over
 * max_body). */
int igw_header_decode(const uint8_t *buf, size_t len, uint64_t max_body, igw_header *out_h);

/* A whole TRANSFORM message (106 bytes). m = R11 R21 R31 R12 R22 R32 R13 R23 R33 TX TY TZ. */
int igw_transform_encode(uint8_t *buf, size_t cap, const char *device, uint64_t timestamp, const float m[12],
                         size_t *out_len);
/* A TRANSFORM body (48 bytes) whose CRC the header gave: IGW_OK, IGW_ERR_LENGTH or IGW_ERR_CRC. */
int igw_transform_decode(const uint8_t *body, size_t len, uint64_t crc, float out_m[12]);

#endif
