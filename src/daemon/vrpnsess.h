/* vrpnsess — what a VRPN client sends the daemon's tracker server, as a pure state machine:
 * its cookie (version check), then the message stream — sender and type descriptions (to
 * learn the client's ids for our tracker name and for "vrpn_Base ping_message"), the UDP
 * description that moves reports to datagrams, and pings to answer. Bytes in, events out;
 * no I/O, no allocation, no clock, so it is unit-tested and fuzzed (fuzz_vrpnsess) apart
 * from the sockets of out_vrpn. */
#ifndef TCD_VRPNSESS_H
#define TCD_VRPNSESS_H

#include "proto/vrpn_wire.h"

#include <stddef.h>
#include <stdint.h>

/* Unparsed input a session holds: one largest accepted message (header, payload, padding). */
#define TCD_VRPNSESS_IN_CAP (VRW_HEADER_LEN + VRW_MAX_IN_PAYLOAD + 8)
/* ... so an open session always has room: what stays buffered is less than a message. */
_Static_assert(TCD_VRPNSESS_IN_CAP > VRW_HEADER_LEN + ((VRW_MAX_IN_PAYLOAD + 7) / 8) * 8,
               "a largest message and one more byte must fit");

enum tcd_vrpnsess_state { TCD_VRPNSESS_COOKIE = 0, TCD_VRPNSESS_RUN = 1, TCD_VRPNSESS_CLOSED = 2 };

typedef struct {
    int state;                 /* enum tcd_vrpnsess_state */
    char tracker[VRW_NAME_MAX + 1]; /* our tracker's name, as the client must describe it */
    uint8_t in[TCD_VRPNSESS_IN_CAP];
    size_t in_len;
    int32_t ping_type;         /* the client's id for "vrpn_Base ping_message", -1 = none */
    int32_t tracker_sender;    /* the client's id for our tracker name, -1 = none */
    uint16_t udp_port;         /* from a UDP description, 0 = none: reports go over TCP */
    uint32_t udp_ip;           /* the address it named (we send to the TCP peer anyway) */
} tcd_vrpnsess;

/* What one feed found. */
typedef struct {
    int running;               /* the cookie was accepted by this feed */
    int other_minor;           /* ... with another minor version than ours */
    char minor[3];             /* that version's two digits ("??" if they are not digits) */
    int pings;                 /* pings from the client to our tracker: answer each with a pong */
    int udp_described;         /* a (new) UDP description: udp_port/udp_ip are set */
    const char *close;         /* not NULL: the client broke the protocol; close it, why */
} tcd_vrpnsess_events;

/* tracker: our name (at most VRW_NAME_MAX bytes are kept). */
void tcd_vrpnsess_init(tcd_vrpnsess *s, const char *tracker);
/* How many bytes the next feed takes (> 0 unless the session is closed). */
size_t tcd_vrpnsess_room(const tcd_vrpnsess *s);
/* Take up to tcd_vrpnsess_room() bytes; returns how many were taken (all of n unless n
 * exceeds the room or the session closed). Never fails on input: bad bytes end in
 * ev->close and state CLOSED. */
size_t tcd_vrpnsess_feed(tcd_vrpnsess *s, const uint8_t *b, size_t n, tcd_vrpnsess_events *ev);

#endif
