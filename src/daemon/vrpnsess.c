/* vrpnsess — the VRPN client's side of a connection to our tracker server, parsed. */
#include "daemon/vrpnsess.h"

#include <string.h>

void tcd_vrpnsess_init(tcd_vrpnsess *s, const char *tracker)
{
    memset(s, 0, sizeof *s);
    s->state = TCD_VRPNSESS_COOKIE;
    s->ping_type = -1;
    s->tracker_sender = -1;
    size_t n = strlen(tracker);
    if (n > VRW_NAME_MAX)
        n = VRW_NAME_MAX;
    memcpy(s->tracker, tracker, n);
    s->tracker[n] = 0;
}

size_t tcd_vrpnsess_room(const tcd_vrpnsess *s)
{
    return s->state == TCD_VRPNSESS_CLOSED ? 0 : sizeof s->in - s->in_len;
}

static void on_message(tcd_vrpnsess *s, const vrw_header *h, const uint8_t *payload, tcd_vrpnsess_events *ev)
{
    size_t plen = h->len - VRW_HEADER_LEN;
    char name[VRW_NAME_MAX + 1];
    /* A description gives the client's id for a name in the sender field; ids are never
     * negative (negative types are the system's), so a negative one teaches nothing —
     * else "sender -1" would match a tracker that was never described. */
    switch (h->type) {
    case VRW_SENDER_DESCRIPTION:
        if (h->sender >= 0 && vrw_parse_description(payload, plen, name, sizeof name) == VRW_OK &&
            strcmp(name, s->tracker) == 0)
            s->tracker_sender = h->sender;
        return;
    case VRW_TYPE_DESCRIPTION:
        if (h->sender >= 0 && vrw_parse_description(payload, plen, name, sizeof name) == VRW_OK &&
            strcmp(name, VRW_TYPE_PING) == 0)
            s->ping_type = h->sender;
        return;
    case VRW_UDP_DESCRIPTION: {
        uint32_t ip;
        uint16_t port;
        if (vrw_parse_udp_description(h, payload, plen, &ip, &port) == VRW_OK) {
            s->udp_ip = ip;
            s->udp_port = port;
            ev->udp_described = 1;
        }
        return;
    }
    default:
        break;
    }
    if (s->ping_type >= 0 && s->tracker_sender >= 0 && h->type == s->ping_type && h->sender == s->tracker_sender)
        ev->pings++;
    /* anything else (other devices' messages, log descriptions, ...): ignored */
}

static void closed(tcd_vrpnsess *s, tcd_vrpnsess_events *ev, const char *why)
{
    s->state = TCD_VRPNSESS_CLOSED;
    s->in_len = 0;
    ev->close = why;
}

size_t tcd_vrpnsess_feed(tcd_vrpnsess *s, const uint8_t *b, size_t n, tcd_vrpnsess_events *ev)
{
    memset(ev, 0, sizeof *ev);
    size_t room = tcd_vrpnsess_room(s);
    if (n > room)
        n = room;
    if (n == 0)
        return 0;
    memcpy(s->in + s->in_len, b, n);
    s->in_len += n;
    size_t off = 0;
    if (s->state == TCD_VRPNSESS_COOKIE) {
        if (s->in_len < VRW_COOKIE_LEN)
            return n;
        int rc = vrw_cookie_check(s->in);
        if (rc < 0) {
            closed(s, ev, "not a VRPN 07 client (bad cookie)");
            return n;
        }
        if (rc == VRW_MINOR_VERSION) {
            /* VRPN compares only through the major version's '.', so the minor's two bytes
             * can be anything: digits are reported, anything else as "??" (it goes to a log). */
            ev->other_minor = 1;
            int digits = s->in[14] >= '0' && s->in[14] <= '9' && s->in[15] >= '0' && s->in[15] <= '9';
            memcpy(ev->minor, digits ? (const char *)s->in + 14 : "??", 2);
        }
        s->state = TCD_VRPNSESS_RUN;
        ev->running = 1;
        off = VRW_COOKIE_LEN;
    }
    for (;;) {
        vrw_header h;
        const uint8_t *payload;
        size_t used;
        int rc = vrw_next_message(s->in + off, s->in_len - off, VRW_MAX_IN_PAYLOAD, &h, &payload, &used);
        if (rc == VRW_NEED_MORE)
            break;
        if (rc < 0) {
            closed(s, ev, "garbage on the connection (bad message length)");
            return n;
        }
        on_message(s, &h, payload, ev);
        off += used;
    }
    memmove(s->in, s->in + off, s->in_len - off);
    s->in_len -= off;
    return n;
}
