/* vrpn_wire — the VRPN wire format, server side: the 24-byte cookie, message framing,
 * sender/type/UDP descriptions, tracker Pos_Quat, text messages, and the UDP "lob"
 * connection request. Pure functions on bytes (no I/O, no allocation) so they can be
 * unit-tested and fuzzed; all integers on the wire are big-endian.
 * Facts: /work/shared/reference/vrpn-wire.md (VRPN 07.38). */
#ifndef VRW_WIRE_H
#define VRW_WIRE_H

#include <stddef.h>
#include <stdint.h>

#define VRW_DEFAULT_PORT 3883
#define VRW_COOKIE_LEN 24
#define VRW_HEADER_LEN 24
#define VRW_POS_QUAT_LEN 64         /* payload of "vrpn_Tracker Pos_Quat" */
#define VRW_POS_QUAT_MSG_LEN (VRW_HEADER_LEN + VRW_POS_QUAT_LEN)
#define VRW_TEXT_LEN 1024            /* char[] of "vrpn_Base text_message" */
#define VRW_TEXT_PAYLOAD_LEN (8 + VRW_TEXT_LEN)
#define VRW_NAME_MAX 95              /* sender/type names, without the NUL */
#define VRW_MAX_DGRAM 1472           /* one Ethernet-sized UDP datagram */
#define VRW_MAX_IN_PAYLOAD 4096      /* largest message we accept from a client */

/* System message types (negative type ids). */
enum { VRW_SENDER_DESCRIPTION = -1, VRW_TYPE_DESCRIPTION = -2, VRW_UDP_DESCRIPTION = -3 };

/* Names of the message types a tracker server uses. */
#define VRW_TYPE_POS_QUAT "vrpn_Tracker Pos_Quat"
#define VRW_TYPE_PING "vrpn_Base ping_message"
#define VRW_TYPE_PONG "vrpn_Base pong_message"
#define VRW_TYPE_TEXT "vrpn_Base text_message"

enum { VRW_TEXT_NORMAL = 0, VRW_TEXT_WARNING = 1, VRW_TEXT_ERROR = 2 };

/* Return codes (negative = error). */
enum {
    VRW_OK = 0,
    VRW_NEED_MORE = 1,        /* vrw_next_message: not a whole message yet */
    VRW_MINOR_VERSION = 2,    /* vrw_cookie_check: same major version, other minor */
    VRW_ERR_SPACE = -1,       /* output buffer too small */
    VRW_ERR_ARG = -2,         /* bad argument (name too long, ...) */
    VRW_ERR_COOKIE = -3,      /* not a VRPN cookie / other major version */
    VRW_ERR_LENGTH = -4,      /* length field impossible or over our limit */
    VRW_ERR_FORMAT = -5,      /* payload does not have the expected layout */
};

typedef struct {
    uint32_t len;       /* 24 + payload length, unpadded */
    uint32_t sec, usec; /* message time */
    int32_t sender;     /* sender id (or UDP port in a UDP_DESCRIPTION) */
    int32_t type;       /* type id, negative = system */
    uint32_t seq;       /* informational; receivers ignore it */
} vrw_header;

typedef struct {
    int32_t sensor;
    double pos[3];      /* metres */
    double quat[4];     /* x, y, z, w (VRPN's order) */
} vrw_pos_quat;

const char *vrw_strerror(int rc);

/* Our cookie: "vrpn: ver. 07.38", two spaces, log mode '0', NUL padding to 24 bytes. */
void vrw_cookie_write(uint8_t out[VRW_COOKIE_LEN]);
/* A peer's 24 cookie bytes: VRW_OK, VRW_MINOR_VERSION or VRW_ERR_COOKIE. */
int vrw_cookie_check(const uint8_t in[VRW_COOKIE_LEN]);

/* Bytes a message with plen payload bytes takes on the wire (header + padded payload). */
size_t vrw_msg_size(size_t plen);
/* Header + payload + zero padding to 8 at buf. *out_len = bytes written. */
int vrw_encode(uint8_t *buf, size_t cap, const vrw_header *h, const uint8_t *payload, size_t plen,
               size_t *out_len);
/* One whole message at the start of buf[0..len): VRW_OK with *out_h, *out_payload (h.len-24
 * bytes) and *out_used (padded size); VRW_NEED_MORE; or VRW_ERR_LENGTH if the length field
 * is below 24 or the payload over max_payload (the stream cannot be resynchronised). */
int vrw_next_message(const uint8_t *buf, size_t len, size_t max_payload, vrw_header *out_h,
                     const uint8_t **out_payload, size_t *out_used);

/* SENDER_DESCRIPTION (type -1) or TYPE_DESCRIPTION (type -2) of id = name. */
int vrw_encode_description(uint8_t *buf, size_t cap, int32_t which, int32_t id, const char *name,
                           uint32_t sec, uint32_t usec, size_t *out_len);
/* The name in a SENDER/TYPE description payload: uint32 length (with NUL), name, NUL. */
int vrw_parse_description(const uint8_t *payload, size_t plen, char *out_name, size_t namecap);
/* UDP_DESCRIPTION: port in the header's sender field, dotted IPv4 + NUL as payload. */
int vrw_encode_udp_description(uint8_t *buf, size_t cap, const char *ipv4, uint16_t port, uint32_t sec,
                               uint32_t usec, size_t *out_len);
/* The address and port of a UDP_DESCRIPTION (dotted IPv4 only). */
int vrw_parse_udp_description(const vrw_header *h, const uint8_t *payload, size_t plen, uint32_t *out_ipv4,
                              uint16_t *out_port);

/* A whole "vrpn_Tracker Pos_Quat" message (88 bytes). */
int vrw_encode_pos_quat(uint8_t *buf, size_t cap, int32_t sender, int32_t type, uint32_t sec, uint32_t usec,
                        uint32_t seq, const vrw_pos_quat *pq, size_t *out_len);
int vrw_decode_pos_quat(const uint8_t *payload, size_t plen, vrw_pos_quat *out_pq);
/* A whole "vrpn_Base text_message" (text truncated to 1023 bytes). */
int vrw_encode_text(uint8_t *buf, size_t cap, int32_t sender, int32_t type, uint32_t sec, uint32_t usec,
                    uint32_t severity, const char *text, size_t *out_len);

/* A UDP lob datagram "HOST PORT\0": HOST made of letters, digits and '.', PORT 1024..65535,
 * the NUL present (trailing bytes after it are ignored). VRW_OK or VRW_ERR_FORMAT. */
int vrw_parse_lob(const uint8_t *dgram, size_t len, char *out_host, size_t hostcap, uint16_t *out_port);

#endif
