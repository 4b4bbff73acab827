/* check_vrpn_wire — the VRPN codec against byte layouts written out by hand from the facts
 * sheet (/work/shared/reference/vrpn-wire.md), round trips, and hostile input: truncated
 * and oversized messages, bad descriptions, and lob datagrams. */
#include <check.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "proto/vrpn_wire.h"

static uint32_t be32(const uint8_t *p) { return (uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | p[3]; }
static uint64_t be64(const uint8_t *p) { return (uint64_t)be32(p) << 32 | be32(p + 4); }

START_TEST(test_cookie)
{
    uint8_t c[VRW_COOKIE_LEN];
    memset(c, 0xAA, sizeof c);
    vrw_cookie_write(c);
    static const char want[] = "vrpn: ver. 07.38  0"; /* magic, two spaces, log mode '0' */
    ck_assert_int_eq(memcmp(c, want, sizeof want - 1), 0);
    for (size_t i = sizeof want - 1; i < VRW_COOKIE_LEN; i++)
        ck_assert_uint_eq(c[i], 0);
    ck_assert_int_eq(vrw_cookie_check(c), VRW_OK);
    /* Another minor version only warns; another major version or junk is refused. */
    uint8_t o[VRW_COOKIE_LEN];
    memcpy(o, c, sizeof o);
    o[15] = '5';
    ck_assert_int_eq(vrw_cookie_check(o), VRW_MINOR_VERSION);
    memcpy(o, c, sizeof o);
    o[12] = '8';
    ck_assert_int_eq(vrw_cookie_check(o), VRW_ERR_COOKIE);
    memset(o, 0, sizeof o);
    ck_assert_int_eq(vrw_cookie_check(o), VRW_ERR_COOKIE);
    memcpy(o, "GET / HTTP/1.1\r\nHost: x\r\n", 24);
    ck_assert_int_eq(vrw_cookie_check(o), VRW_ERR_COOKIE);
}
END_TEST

START_TEST(test_framing_padding)
{
    /* A 5-byte payload: length field 29, padded to 24 + 8 = 32 bytes. */
    uint8_t buf[64];
    memset(buf, 0xEE, sizeof buf);
    vrw_header h = {0, 0x01020304, 0x0A0B0C0D, 7, -3, 99};
    size_t len;
    ck_assert_int_eq(vrw_encode(buf, sizeof buf, &h, (const uint8_t *)"abcde", 5, &len), VRW_OK);
    ck_assert_uint_eq(len, 32);
    ck_assert_uint_eq(be32(buf), 29);
    ck_assert_uint_eq(be32(buf + 4), 0x01020304);
    ck_assert_uint_eq(be32(buf + 8), 0x0A0B0C0D);
    ck_assert_uint_eq(be32(buf + 12), 7);
    ck_assert_uint_eq(be32(buf + 16), 0xFFFFFFFDu);
    ck_assert_uint_eq(be32(buf + 20), 99);
    ck_assert_int_eq(memcmp(buf + 24, "abcde\0\0\0", 8), 0);
    ck_assert_uint_eq(buf[32], 0xEE); /* nothing written past the message */
    ck_assert_int_eq(vrw_encode(buf, 31, &h, (const uint8_t *)"abcde", 5, &len), VRW_ERR_SPACE);

    /* Decode at every truncation: need more until whole. */
    vrw_header d;
    const uint8_t *pl;
    size_t used;
    for (size_t n = 0; n < 32; n++)
        ck_assert_int_eq(vrw_next_message(buf, n, 4096, &d, &pl, &used), VRW_NEED_MORE);
    ck_assert_int_eq(vrw_next_message(buf, 32, 4096, &d, &pl, &used), VRW_OK);
    ck_assert_uint_eq(used, 32);
    ck_assert_uint_eq(d.len, 29);
    ck_assert_int_eq(d.sender, 7);
    ck_assert_int_eq(d.type, -3);
    ck_assert_ptr_eq(pl, buf + 24);
    /* Empty payload: exactly the header. */
    ck_assert_int_eq(vrw_encode(buf, sizeof buf, &h, NULL, 0, &len), VRW_OK);
    ck_assert_uint_eq(len, 24);
    ck_assert_uint_eq(be32(buf), 24);
}
END_TEST

START_TEST(test_bad_lengths)
{
    uint8_t buf[32] = {0};
    vrw_header d;
    const uint8_t *pl;
    size_t used;
    for (uint32_t l = 0; l < 24; l++) {
        buf[3] = (uint8_t)l;
        ck_assert_int_eq(vrw_next_message(buf, sizeof buf, 4096, &d, &pl, &used), VRW_ERR_LENGTH);
    }
    /* Over the caller's limit, and the 32-bit wrap case. */
    buf[0] = 0, buf[1] = 0, buf[2] = 0x10, buf[3] = 0x19; /* 4096 + 25 */
    ck_assert_int_eq(vrw_next_message(buf, sizeof buf, 4096, &d, &pl, &used), VRW_ERR_LENGTH);
    memset(buf, 0xFF, 4);
    ck_assert_int_eq(vrw_next_message(buf, sizeof buf, 4096, &d, &pl, &used), VRW_ERR_LENGTH);
}
END_TEST

START_TEST(test_descriptions)
{
    uint8_t buf[256];
    size_t len;
    ck_assert_int_eq(vrw_encode_description(buf, sizeof buf, VRW_SENDER_DESCRIPTION, 0, "Tracker0", 1, 2, &len),
                     VRW_OK);
    /* payload = uint32 9, "Tracker0\0": 13 bytes -> length 37, padded 40. */
    ck_assert_uint_eq(len, 40);
    ck_assert_uint_eq(be32(buf), 37);
    ck_assert_uint_eq(be32(buf + 12), 0);
    ck_assert_uint_eq(be32(buf + 16), 0xFFFFFFFFu);
    ck_assert_uint_eq(be32(buf + 24), 9);
    ck_assert_int_eq(memcmp(buf + 28, "Tracker0\0", 9), 0);
    char name[VRW_NAME_MAX + 1];
    ck_assert_int_eq(vrw_parse_description(buf + 24, 13, name, sizeof name), VRW_OK);
    ck_assert_str_eq(name, "Tracker0");

    ck_assert_int_eq(vrw_encode_description(buf, sizeof buf, VRW_TYPE_DESCRIPTION, 2, "vrpn_Base text_message", 0, 0,
                                            &len), VRW_OK);
    ck_assert_uint_eq(be32(buf + 12), 2);
    ck_assert_uint_eq(be32(buf + 16), 0xFFFFFFFEu);
    ck_assert_uint_eq(be32(buf + 24), 23);

    /* Names are limited to 95 characters; an empty one is not a name. */
    char longname[97];
    memset(longname, 'n', 96);
    longname[96] = '\0';
    ck_assert_int_eq(vrw_encode_description(buf, sizeof buf, VRW_TYPE_DESCRIPTION, 0, longname, 0, 0, &len),
                     VRW_ERR_ARG);
    longname[95] = '\0';
    ck_assert_int_eq(vrw_encode_description(buf, sizeof buf, VRW_TYPE_DESCRIPTION, 0, longname, 0, 0, &len), VRW_OK);
    ck_assert_int_eq(vrw_encode_description(buf, sizeof buf, VRW_TYPE_DESCRIPTION, 0, "", 0, 0, &len), VRW_ERR_ARG);
    ck_assert_int_eq(vrw_encode_description(buf, sizeof buf, -3, 0, "x", 0, 0, &len), VRW_ERR_ARG);

    /* Hostile payloads: length past the end, missing NUL, NUL inside, zero length. */
    static const uint8_t past[] = {0, 0, 0, 20, 'a', 'b', 0};
    static const uint8_t nonul[] = {0, 0, 0, 3, 'a', 'b', 'c'};
    static const uint8_t inner[] = {0, 0, 0, 4, 'a', 0, 'c', 0};
    static const uint8_t zero[] = {0, 0, 0, 0, 0};
    static const uint8_t huge[] = {0xFF, 0xFF, 0xFF, 0xFF, 'a', 0};
    ck_assert_int_eq(vrw_parse_description(past, sizeof past, name, sizeof name), VRW_ERR_FORMAT);
    ck_assert_int_eq(vrw_parse_description(nonul, sizeof nonul, name, sizeof name), VRW_ERR_FORMAT);
    ck_assert_int_eq(vrw_parse_description(inner, sizeof inner, name, sizeof name), VRW_ERR_FORMAT);
    ck_assert_int_eq(vrw_parse_description(zero, sizeof zero, name, sizeof name), VRW_ERR_FORMAT);
    ck_assert_int_eq(vrw_parse_description(huge, sizeof huge, name, sizeof name), VRW_ERR_FORMAT);
    ck_assert_int_eq(vrw_parse_description(past, 3, name, sizeof name), VRW_ERR_FORMAT);
}
END_TEST

START_TEST(test_udp_description)
{
    uint8_t buf[64];
    size_t len;
    ck_assert_int_eq(vrw_encode_udp_description(buf, sizeof buf, "127.0.0.1", 40123, 0, 0, &len), VRW_OK);
    ck_assert_uint_eq(be32(buf + 12), 40123); /* the port rides in the sender field */
    ck_assert_uint_eq(be32(buf + 16), 0xFFFFFFFDu);
    ck_assert_int_eq(memcmp(buf + 24, "127.0.0.1\0", 10), 0);
    vrw_header h;
    const uint8_t *pl;
    size_t used;
    ck_assert_int_eq(vrw_next_message(buf, len, 4096, &h, &pl, &used), VRW_OK);
    uint32_t ip;
    uint16_t port;
    ck_assert_int_eq(vrw_parse_udp_description(&h, pl, h.len - 24, &ip, &port), VRW_OK);
    ck_assert_uint_eq(ip, 0x7F000001u);
    ck_assert_uint_eq(port, 40123);
    /* Port out of range, non-dotted address, no NUL. */
    h.sender = 0;
    ck_assert_int_eq(vrw_parse_udp_description(&h, pl, h.len - 24, &ip, &port), VRW_ERR_FORMAT);
    h.sender = 70000;
    ck_assert_int_eq(vrw_parse_udp_description(&h, pl, h.len - 24, &ip, &port), VRW_ERR_FORMAT);
    h.sender = 5000;
    ck_assert_int_eq(vrw_parse_udp_description(&h, (const uint8_t *)"localhost\0", 10, &ip, &port), VRW_ERR_FORMAT);
    ck_assert_int_eq(vrw_parse_udp_description(&h, (const uint8_t *)"1.2.3.4", 7, &ip, &port), VRW_ERR_FORMAT);
    ck_assert_int_eq(vrw_parse_udp_description(&h, (const uint8_t *)"1.2.3.256\0", 10, &ip, &port), VRW_ERR_FORMAT);
    ck_assert_int_eq(vrw_encode_udp_description(buf, sizeof buf, "host", 1, 0, 0, &len), VRW_ERR_ARG);
}
END_TEST

START_TEST(test_pos_quat_layout)
{
    uint8_t buf[128];
    size_t len;
    vrw_pos_quat pq = {3, {1.0, -2.0, 0.5}, {0.0, 0.0, 0.0, 1.0}};
    ck_assert_int_eq(vrw_encode_pos_quat(buf, sizeof buf, 0, 0, 1700000000, 250000, 5, &pq, &len), VRW_OK);
    ck_assert_uint_eq(len, 88);
    ck_assert_uint_eq(be32(buf), 88);
    ck_assert_uint_eq(be32(buf + 4), 1700000000u);
    ck_assert_uint_eq(be32(buf + 8), 250000u);
    ck_assert_uint_eq(be32(buf + 24), 3);
    ck_assert_uint_eq(be32(buf + 28), 3);
    /* IEEE-754 doubles, big-endian: 1.0, -2.0, 0.5; quaternion x y z w = 0 0 0 1. */
    ck_assert_uint_eq(be64(buf + 32), 0x3FF0000000000000ULL);
    ck_assert_uint_eq(be64(buf + 40), 0xC000000000000000ULL);
    ck_assert_uint_eq(be64(buf + 48), 0x3FE0000000000000ULL);
    ck_assert_uint_eq(be64(buf + 56), 0);
    ck_assert_uint_eq(be64(buf + 64), 0);
    ck_assert_uint_eq(be64(buf + 72), 0);
    ck_assert_uint_eq(be64(buf + 80), 0x3FF0000000000000ULL);
    vrw_header h;
    const uint8_t *pl;
    size_t used;
    ck_assert_int_eq(vrw_next_message(buf, len, 4096, &h, &pl, &used), VRW_OK);
    vrw_pos_quat back;
    ck_assert_int_eq(vrw_decode_pos_quat(pl, h.len - 24, &back), VRW_OK);
    ck_assert_int_eq(back.sensor, 3);
    ck_assert(back.pos[1] == -2.0 && back.quat[3] == 1.0);
    /* Receivers reject any other length. */
    ck_assert_int_eq(vrw_decode_pos_quat(pl, 63, &back), VRW_ERR_FORMAT);
    ck_assert_int_eq(vrw_decode_pos_quat(pl, 72, &back), VRW_ERR_FORMAT);
    ck_assert_int_eq(vrw_encode_pos_quat(buf, 87, 0, 0, 0, 0, 0, &pq, &len), VRW_ERR_SPACE);
}
END_TEST

START_TEST(test_text)
{
    static uint8_t buf[2048];
    size_t len;
    ck_assert_int_eq(vrw_encode_text(buf, sizeof buf, 0, 2, 0, 0, VRW_TEXT_WARNING, "device stalled", &len), VRW_OK);
    ck_assert_uint_eq(be32(buf), 24 + 1032);
    ck_assert_uint_eq(len, 24 + 1032);
    ck_assert_uint_eq(be32(buf + 16), 2);
    ck_assert_uint_eq(be32(buf + 24), 1);
    ck_assert_uint_eq(be32(buf + 28), 0);
    ck_assert_str_eq((const char *)buf + 32, "device stalled");
    for (size_t i = 32 + 14; i < 32 + 1024; i++)
        ck_assert_uint_eq(buf[i], 0);
    /* Overlong text is cut, always NUL-terminated. */
    static char big[3000];
    memset(big, 'x', sizeof big - 1);
    ck_assert_int_eq(vrw_encode_text(buf, sizeof buf, 0, 2, 0, 0, 0, big, &len), VRW_OK);
    ck_assert_uint_eq(buf[32 + 1023], 0);
    ck_assert_uint_eq(buf[32 + 1022], 'x');
}
END_TEST

START_TEST(test_lob)
{
    char host[64];
    uint16_t port;
    ck_assert_int_eq(vrw_parse_lob((const uint8_t *)"127.0.0.1 34631", 16, host, sizeof host, &port), VRW_OK);
    ck_assert_str_eq(host, "127.0.0.1");
    ck_assert_uint_eq(port, 34631);
    ck_assert_int_eq(vrw_parse_lob((const uint8_t *)"myhost 2000", 12, host, sizeof host, &port), VRW_OK);
    ck_assert_str_eq(host, "myhost");
    static const struct { const char *s; size_t n; } bad[] = {
        {"127.0.0.1 34631", 15},   /* no NUL */
        {"127.0.0.1 1023", 15},    /* privileged port */
        {"127.0.0.1 0", 12},
        {"127.0.0.1 65536", 16},
        {"127.0.0.1 999999", 17},
        {"127.0.0.1", 10},         /* no port */
        {" 5000", 6},              /* no host */
        {"evil;rm 5000", 13},      /* not alphanumeric/'.' */
        {"a-b 5000", 9},
        {"1.2.3.4 50x0", 13},
        {"1.2.3.4  5000", 14},
        {"1.2.3.4 -5000", 14},
        {"", 1},
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++)
        ck_assert_msg(vrw_parse_lob((const uint8_t *)bad[i].s, bad[i].n, host, sizeof host, &port) == VRW_ERR_FORMAT,
                      "lob '%s' accepted", bad[i].s);
    ck_assert_int_eq(vrw_parse_lob((const uint8_t *)"127.0.0.1 5000", 15, host, 5, &port), VRW_ERR_FORMAT);
}
END_TEST

/* Random bytes through the decoders never crash or read past the buffer (run under ASan
 * in the sanitizer build) and never report a message longer than the input. */
START_TEST(test_random_input)
{
    uint64_t x = 0x243F6A8885A308D3ULL;
    uint8_t buf[300];
    for (int iter = 0; iter < 20000; iter++) {
        size_t n = (size_t)(iter % (int)sizeof buf);
        for (size_t i = 0; i < n; i++) {
            x ^= x << 13, x ^= x >> 7, x ^= x << 17;
            buf[i] = (uint8_t)x;
        }
        if (n >= 4 && (iter & 1)) { /* plausible lengths to reach the payload parsers */
            buf[0] = buf[1] = 0;
            buf[2] = 0;
            buf[3] = (uint8_t)(24 + (x >> 40) % 100);
        }
        vrw_header h;
        const uint8_t *pl;
        size_t used;
        int rc = vrw_next_message(buf, n, 4096, &h, &pl, &used);
        if (rc == VRW_OK) {
            ck_assert_uint_le(used, n);
            char name[VRW_NAME_MAX + 1];
            vrw_parse_description(pl, h.len - 24, name, sizeof name);
            uint32_t ip;
            uint16_t port;
            vrw_parse_udp_description(&h, pl, h.len - 24, &ip, &port);
            vrw_pos_quat pq;
            vrw_decode_pos_quat(pl, h.len - 24, &pq);
        }
        char host[64];
        uint16_t port;
        if (vrw_parse_lob(buf, n, host, sizeof host, &port) == VRW_OK)
            ck_assert_uint_ge(port, 1024);
    }
}
END_TEST

static Suite *vrpn_wire_suite(void)
{
    Suite *s = suite_create("vrpn_wire");
    TCase *tc = tcase_create("core");
    tcase_add_test(tc, test_cookie);
    tcase_add_test(tc, test_framing_padding);
    tcase_add_test(tc, test_bad_lengths);
    tcase_add_test(tc, test_descriptions);
    tcase_add_test(tc, test_udp_description);
    tcase_add_test(tc, test_pos_quat_layout);
    tcase_add_test(tc, test_text);
    tcase_add_test(tc, test_lob);
    tcase_add_test(tc, test_random_input);
    suite_add_tcase(s, tc);
    return s;
}

int main(void)
{
    SRunner *sr = srunner_create(vrpn_wire_suite());
    srunner_run_all(sr, CK_NORMAL);
    int failed = srunner_ntests_failed(sr);
    srunner_free(sr);
    return failed ? EXIT_FAILURE : EXIT_SUCCESS;
}
