/* vrpn_wire — VRPN cookie, framing and the few messages a tracker server needs. */
#include "proto/vrpn_wire.h"

#include <ctype.h>
#include <stdio.h>
#include <string.h>

#define VRW_MAGIC "vrpn: ver. 07.38"
#define VRW_MAGIC_MAJOR_LEN 14 /* "vrpn: ver. 07." : receivers compare through the last '.' */
#define VRW_ALIGN 8

const char *vrw_strerror(int rc)
{
    switch (rc) {
    case VRW_OK: return "ok";
    case VRW_NEED_MORE: return "incomplete message";
    case VRW_MINOR_VERSION: return "other VRPN minor version";
    case VRW_ERR_SPACE: return "buffer too small";
    case VRW_ERR_ARG: return "bad argument";
    case VRW_ERR_COOKIE: return "not a VRPN 07 cookie";
    case VRW_ERR_LENGTH: return "bad message length";
    case VRW_ERR_FORMAT: return "bad payload";
    default: return "?";
    }
}

static void put32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v >> 24);
    p[1] = (uint8_t)(v >> 16);
    p[2] = (uint8_t)(v >> 8);
    p[3] = (uint8_t)v;
}

static uint32_t get32(const uint8_t *p)
{
    return (uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | p[3];
}

static void put_f64(uint8_t *p, double d)
{
    uint64_t u;
    memcpy(&u, &d, sizeof u);
    put32(p, (uint32_t)(u >> 32));
    put32(p + 4, (uint32_t)u);
}

static double get_f64(const uint8_t *p)
{
    uint64_t u = (uint64_t)get32(p) << 32 | get32(p + 4);
    double d;
    memcpy(&d, &u, sizeof d);
    return d;
}

void vrw_cookie_write(uint8_t out[VRW_COOKIE_LEN])
{
    memset(out, 0, VRW_COOKIE_LEN);
    memcpy(out, VRW_MAGIC "  0", sizeof VRW_MAGIC + 2);
}

int vrw_cookie_check(const uint8_t in[VRW_COOKIE_LEN])
{
    if (memcmp(in, VRW_MAGIC, VRW_MAGIC_MAJOR_LEN) != 0)
        return VRW_ERR_COOKIE;
    return memcmp(in, VRW_MAGIC, sizeof VRW_MAGIC - 1) == 0 ? VRW_OK : VRW_MINOR_VERSION;
}

static size_t pad8(size_t n) { return (n + VRW_ALIGN - 1) / VRW_ALIGN * VRW_ALIGN; }

size_t vrw_msg_size(size_t plen) { return VRW_HEADER_LEN + pad8(plen); }

int vrw_encode(uint8_t *buf, size_t cap, const vrw_header *h, const uint8_t *payload, size_t plen,
               size_t *out_len)
{
    if (plen > UINT32_MAX - VRW_HEADER_LEN - VRW_ALIGN)
        return VRW_ERR_ARG;
    size_t total = vrw_msg_size(plen);
    if (total > cap)
        return VRW_ERR_SPACE;
    put32(buf, (uint32_t)(VRW_HEADER_LEN + plen));
    put32(buf + 4, h->sec);
    put32(buf + 8, h->usec);
    put32(buf + 12, (uint32_t)h->sender);
    put32(buf + 16, (uint32_t)h->type);
    put32(buf + 20, h->seq);
    if (plen)
        memcpy(buf + VRW_HEADER_LEN, payload, plen);
    memset(buf + VRW_HEADER_LEN + plen, 0, total - VRW_HEADER_LEN - plen);
    *out_len = total;
    return VRW_OK;
}

int vrw_next_message(const uint8_t *buf, size_t len, size_t max_payload, vrw_header *out_h,
                     const uint8_t **out_payload, size_t *out_used)
{
    if (len < 4)
        return VRW_NEED_MORE;
    uint32_t mlen = get32(buf);
    if (mlen < VRW_HEADER_LEN || mlen - VRW_HEADER_LEN > max_payload)
        return VRW_ERR_LENGTH;
    size_t total = vrw_msg_size(mlen - VRW_HEADER_LEN);
    if (len < total)
        return VRW_NEED_MORE;
    out_h->len = mlen;
    out_h->sec = get32(buf + 4);
    out_h->usec = get32(buf + 8);
    out_h->sender = (int32_t)get32(buf + 12);
    out_h->type = (int32_t)get32(buf + 16);
    out_h->seq = get32(buf + 20);
    *out_payload = buf + VRW_HEADER_LEN;
    *out_used = total;
    return VRW_OK;
}

int vrw_encode_description(uint8_t *buf, size_t cap, int32_t which, int32_t id, const char *name,
                           uint32_t sec, uint32_t usec, size_t *out_len)
{
    size_t nl = strlen(name);
    if ((which != VRW_SENDER_DESCRIPTION && which != VRW_TYPE_DESCRIPTION) || nl == 0 || nl > VRW_NAME_MAX)
        return VRW_ERR_ARG;
    uint8_t payload[4 + VRW_NAME_MAX + 1];
    put32(payload, (uint32_t)(nl + 1));
    memcpy(payload + 4, name, nl + 1);
    vrw_header h = {0, sec, usec, id, which, 0};
    return vrw_encode(buf, cap, &h, payload, 4 + nl + 1, out_len);
}

int vrw_parse_description(const uint8_t *payload, size_t plen, char *out_name, size_t namecap)
{
    if (plen < 5)
        return VRW_ERR_FORMAT;
    uint32_t nl = get32(payload);
    /* The length counts the NUL; the name must end there and contain no other NUL. */
    if (nl < 2 || nl > VRW_NAME_MAX + 1 || nl > plen - 4 || nl > namecap)
        return VRW_ERR_FORMAT;
    const uint8_t *name = payload + 4;
    if (name[nl - 1] != '\0' || memchr(name, '\0', nl - 1))
        return VRW_ERR_FORMAT;
    memcpy(out_name, name, nl);
    return VRW_OK;
}

static int parse_dotted(const char *s, uint32_t *out)
{
    uint32_t a = 0;
    int parts = 0;
    const char *p = s;
    while (parts < 4) {
        if (!isdigit((unsigned char)*p))
            return -1;
        unsigned v = 0;
        int digits = 0;
        while (isdigit((unsigned char)*p) && digits < 4) {
            v = v * 10 + (unsigned)(*p++ - '0');
            digits++;
        }
        if (digits > 3 || v > 255)
            return -1;
        a = a << 8 | v;
        parts++;
        if (parts < 4 && *p++ != '.')
            return -1;
    }
    if (*p != '\0')
        return -1;
    *out = a;
    return 0;
}

int vrw_encode_udp_description(uint8_t *buf, size_t cap, const char *ipv4, uint16_t port, uint32_t sec,
                               uint32_t usec, size_t *out_len)
{
    uint32_t a;
    if (parse_dotted(ipv4, &a) < 0)
        return VRW_ERR_ARG;
    vrw_header h = {0, sec, usec, port, VRW_UDP_DESCRIPTION, 0};
    return vrw_encode(buf, cap, &h, (const uint8_t *)ipv4, strlen(ipv4) + 1, out_len);
}

int vrw_parse_udp_description(const vrw_header *h, const uint8_t *payload, size_t plen, uint32_t *out_ipv4,
                              uint16_t *out_port)
{
    char ip[16];
    if (h->type != VRW_UDP_DESCRIPTION || h->sender < 1 || h->sender > 65535 || plen < 8)
        return VRW_ERR_FORMAT;
    const uint8_t *nul = memchr(payload, '\0', plen);
    if (!nul || (size_t)(nul - payload) >= sizeof ip)
        return VRW_ERR_FORMAT;
    memcpy(ip, payload, (size_t)(nul - payload) + 1);
    if (parse_dotted(ip, out_ipv4) < 0)
        return VRW_ERR_FORMAT;
    *out_port = (uint16_t)h->sender;
    return VRW_OK;
}

int vrw_encode_pos_quat(uint8_t *buf, size_t cap, int32_t sender, int32_t type, uint32_t sec, uint32_t usec,
                        uint32_t seq, const vrw_pos_quat *pq, size_t *out_len)
{
    uint8_t p[VRW_POS_QUAT_LEN];
    put32(p, (uint32_t)pq->sensor);
    put32(p + 4, (uint32_t)pq->sensor); /* VRPN's alignment filler: a copy of the sensor */
    for (int i = 0; i < 3; i++)
        put_f64(p + 8 + 8 * i, pq->pos[i]);
    for (int i = 0; i < 4; i++)
        put_f64(p + 32 + 8 * i, pq->quat[i]);
    vrw_header h = {0, sec, usec, sender, type, seq};
    return vrw_encode(buf, cap, &h, p, sizeof p, out_len);
}

int vrw_decode_pos_quat(const uint8_t *payload, size_t plen, vrw_pos_quat *out_pq)
{
    if (plen != VRW_POS_QUAT_LEN)
        return VRW_ERR_FORMAT;
    out_pq->sensor = (int32_t)get32(payload);
    for (int i = 0; i < 3; i++)
        out_pq->pos[i] = get_f64(payload + 8 + 8 * i);
    for (int i = 0; i < 4; i++)
        out_pq->quat[i] = get_f64(payload + 32 + 8 * i);
    return VRW_OK;
}

int vrw_encode_text(uint8_t *buf, size_t cap, int32_t sender, int32_t type, uint32_t sec, uint32_t usec,
                    uint32_t severity, const char *text, size_t *out_len)
{
    uint8_t p[VRW_TEXT_PAYLOAD_LEN];
    memset(p, 0, sizeof p);
    put32(p, severity);
    put32(p + 4, 0); /* level */
    size_t tl = strlen(text);
    if (tl > VRW_TEXT_LEN - 1)
        tl = VRW_TEXT_LEN - 1;
    memcpy(p + 8, text, tl);
    vrw_header h = {0, sec, usec, sender, type, 0};
    return vrw_encode(buf, cap, &h, p, sizeof p, out_len);
}

int vrw_parse_lob(const uint8_t *dgram, size_t len, char *out_host, size_t hostcap, uint16_t *out_port)
{
    const uint8_t *nul = memchr(dgram, '\0', len);
    if (!nul)
        return VRW_ERR_FORMAT;
    const uint8_t *sp = memchr(dgram, ' ', (size_t)(nul - dgram));
    if (!sp || sp == dgram)
        return VRW_ERR_FORMAT;
    size_t hl = (size_t)(sp - dgram);
    if (hl >= hostcap)
        return VRW_ERR_FORMAT;
    for (size_t i = 0; i < hl; i++)
        if (!isalnum(dgram[i]) && dgram[i] != '.')
            return VRW_ERR_FORMAT;
    /* Port: 1..5 decimal digits, nothing else up to the NUL. */
    const uint8_t *p = sp + 1;
    unsigned long port = 0;
    int digits = 0;
    while (p < nul && isdigit(*p) && digits < 6) {
        port = port * 10 + (unsigned long)(*p++ - '0');
        digits++;
    }
    if (p != nul || digits == 0 || digits > 5 || port < 1024 || port > 65535)
        return VRW_ERR_FORMAT;
    memcpy(out_host, dgram, hl);
    out_host[hl] = '\0';
    *out_port = (uint16_t)port;
    return VRW_OK;
}
