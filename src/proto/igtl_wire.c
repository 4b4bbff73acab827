/* igtl_wire — OpenIGTLink header, TRANSFORM body and CRC-64. */
#include "proto/igtl_wire.h"

#include <string.h>

const char *igw_strerror(int rc)
{
    switch (rc) {
    case IGW_OK: return "ok";
    case IGW_NEED_MORE: return "incomplete header";
    case IGW_ERR_SPACE: return "buffer too small";
    case IGW_ERR_ARG: return "bad argument";
    case IGW_ERR_HEADER: return "not an OpenIGTLink header";
    case IGW_ERR_LENGTH: return "bad body size";
    case IGW_ERR_CRC: return "CRC mismatch";
    default: return "?";
    }
}

/* CRC of each 4-bit value shifted to the top nibble: two lookups per byte. */
static const uint64_t crc_nibble[16] = {
    0x0000000000000000ULL, 0x42F0E1EBA9EA3693ULL, 0x85E1C3D753D46D26ULL, 0xC711223CFA3E5BB5ULL,
    0x493366450E42ECDFULL, 0x0BC387AEA7A8DA4CULL, 0xCCD2A5925D9681F9ULL, 0x8E224479F47CB76AULL,
    0x9266CC8A1C85D9BEULL, 0xD0962D61B56FEF2DULL, 0x17870F5D4F51B498ULL, 0x5577EEB6E6BB820BULL,
    0xDB55AACF12C73561ULL, 0x99A54B24BB2D03F2ULL, 0x5EB4691841135847ULL, 0x1C4488F3E8F96ED4ULL,
};

uint64_t igw_crc64(const uint8_t *data, size_t len, uint64_t crc)
{
    for (size_t i = 0; i < len; i++) {
        crc ^= (uint64_t)data[i] << 56;
        crc = (crc << 4) ^ crc_nibble[crc >> 60];
        crc = (crc << 4) ^ crc_nibble[crc >> 60];
    }
    return crc;
}

uint64_t igw_timestamp(int64_t real_ns)
{
    if (real_ns < 0)
        real_ns = 0;
    uint64_t sec = (uint64_t)real_ns / 1000000000u;
    uint64_t ns = (uint64_t)real_ns % 1000000000u;
    uint64_t frac = (ns << 32) / 1000000000u; /* ns < 2^30: no overflow */
    return (sec & 0xFFFFFFFFu) << 32 | frac;
}

static void put16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v >> 8);
    p[1] = (uint8_t)v;
}

static void put64(uint8_t *p, uint64_t v)
{
    for (int i = 0; i < 8; i++)
        p[i] = (uint8_t)(v >> (56 - 8 * i));
}

static uint64_t get64(const uint8_t *p)
{
    uint64_t v = 0;
    for (int i = 0; i < 8; i++)
        v = v << 8 | p[i];
    return v;
}

static int printable(uint8_t c) { return c >= 0x20 && c < 0x7F; }

int igw_device_name_ok(const char *name)
{
    size_t n = strlen(name);
    if (n == 0 || n > IGW_DEVICE_LEN)
        return 0;
    for (size_t i = 0; i < n; i++)
        if (!printable((uint8_t)name[i]))
            return 0;
    return 1;
}

int igw_header_encode(uint8_t *buf, size_t cap, const char *type, const char *device, uint64_t timestamp,
                      uint64_t body_size, uint64_t crc)
{
    size_t tl = strlen(type), dl = strlen(device);
    if (tl == 0 || tl > IGW_TYPE_LEN || dl > IGW_DEVICE_LEN)
        return IGW_ERR_ARG;
    if (cap < IGW_HEADER_LEN)
        return IGW_ERR_SPACE;
    memset(buf, 0, IGW_HEADER_LEN);
    put16(buf, 1);
    memcpy(buf + 2, type, tl);
    memcpy(buf + 14, device, dl);
    put64(buf + 34, timestamp);
    put64(buf + 42, body_size);
    put64(buf + 50, crc);
    return IGW_OK;
}

/* A NUL-padded text field: printable bytes, then only NULs. min = shortest allowed text. */
static int field_ok(const uint8_t *f, size_t n, size_t min, char *out)
{
    size_t len = 0;
    while (len < n && f[len] != 0) {
        if (!printable(f[len]))
            return 0;
        len++;
    }
    for (size_t i = len; i < n; i++)
        if (f[i] != 0)
            return 0;
    memcpy(out, f, len);
    out[len] = '\0';
    return len >= min;
}

int igw_header_decode(const uint8_t *buf, size_t len, uint64_t max_body, igw_header *out_h)
{
    if (len < IGW_HEADER_LEN)
        return IGW_NEED_MORE;
    out_h->version = (uint16_t)(buf[0] << 8 | buf[1]);
    if (out_h->version < 1 || out_h->version > 3)
        return IGW_ERR_HEADER;
    if (!field_ok(buf + 2, IGW_TYPE_LEN, 1, out_h->type) || !field_ok(buf + 14, IGW_DEVICE_LEN, 0, out_h->device))
        return IGW_ERR_HEADER;
    out_h->timestamp = get64(buf + 34);
    out_h->body_size = get64(buf + 42);
    out_h->crc = get64(buf + 50);
    if (out_h->body_size > max_body)
        return IGW_ERR_LENGTH;
    return IGW_OK;
}

int igw_transform_encode(uint8_t *buf, size_t cap, const char *device, uint64_t timestamp, const float m[12],
                         size_t *out_len)
{
    if (!igw_device_name_ok(device))
        return IGW_ERR_ARG;
    if (cap < IGW_TRANSFORM_MSG_LEN)
        return IGW_ERR_SPACE;
    uint8_t *body = buf + IGW_HEADER_LEN;
    for (int i = 0; i < 12; i++) {
        uint32_t u;
        memcpy(&u, &m[i], sizeof u);
        body[4 * i] = (uint8_t)(u >> 24);
        body[4 * i + 1] = (uint8_t)(u >> 16);
        body[4 * i + 2] = (uint8_t)(u >> 8);
        body[4 * i + 3] = (uint8_t)u;
    }
    int rc = igw_header_encode(buf, cap, "TRANSFORM", device, timestamp, IGW_TRANSFORM_BODY_LEN,
                               igw_crc64(body, IGW_TRANSFORM_BODY_LEN, 0));
    if (rc != IGW_OK)
        return rc;
    *out_len = IGW_TRANSFORM_MSG_LEN;
    return IGW_OK;
}

int igw_transform_decode(const uint8_t *body, size_t len, uint64_t crc, float out_m[12])
{
    if (len != IGW_TRANSFORM_BODY_LEN)
        return IGW_ERR_LENGTH;
    if (igw_crc64(body, len, 0) != crc)
        return IGW_ERR_CRC;
    for (int i = 0; i < 12; i++) {
        uint32_t u = (uint32_t)body[4 * i] << 24 | (uint32_t)body[4 * i + 1] << 16 |
                     (uint32_t)body[4 * i + 2] << 8 | body[4 * i + 3];
        memcpy(&out_m[i], &u, sizeof u);
    }
    return IGW_OK;
}
