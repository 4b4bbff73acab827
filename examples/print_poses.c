/*
 * print_poses — the smallest useful trackcald client (compare vrpn_print_devices).
 *
 * Connects to trackcald over its Unix socket or a UDP subscription with libtrackcal-client,
 * prints N calibrated poses and exits. Build it against an installed trackcal with either
 * examples/CMakeLists.txt (find_package(trackcal)) or examples/Makefile (pkg-config).
 *
 *   print_poses --unix /run/trackcald/trackcald.sock -n 10
 *   print_poses --udp 127.0.0.1:3884 -n 100 --raw
 */
#include <trackcal/client.h>
#include <trackcal/proto.h>

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static void usage(FILE *out)
{
    fputs("usage: print_poses (--unix PATH | --udp HOST[:PORT]) [-n COUNT] [--raw] [--timeout S]\n"
          "Print COUNT (default 10) calibrated poses from trackcald, then exit.\n",
          out);
}

/* HOST[:PORT] into host (NUL-terminated) and port; 0 on success. */
static int split_hostport(const char *arg, char *host, size_t cap, uint16_t *port)
{
    const char *colon = strrchr(arg, ':');
    size_t n = colon ? (size_t)(colon - arg) : strlen(arg);
    *port = TCW_DEFAULT_PORT;
    if (n == 0 || n >= cap)
        return -1;
    memcpy(host, arg, n);
    host[n] = '\0';
    if (colon) {
        char *end;
        long p = strtol(colon + 1, &end, 10);
        if (*end || p < 1 || p > 65535)
            return -1;
        *port = (uint16_t)p;
    }
    return 0;
}

int main(int argc, char **argv)
{
    const char *unix_path = NULL, *udp = NULL;
    long count = 10;
    double timeout_s = 5.0;
    int raw = 0;

    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        const char *val = i + 1 < argc ? argv[i + 1] : NULL;
        if (strcmp(a, "--unix") == 0 && val) {
            unix_path = val;
            i++;
        } else if (strcmp(a, "--udp") == 0 && val) {
            udp = val;
            i++;
        } else if (strcmp(a, "-n") == 0 && val) {
            count = strtol(val, NULL, 10);
            i++;
        } else if (strcmp(a, "--timeout") == 0 && val) {
            timeout_s = strtod(val, NULL);
            i++;
        } else if (strcmp(a, "--raw") == 0) {
            raw = 1;
        } else if (strcmp(a, "--help") == 0) {
            usage(stdout);
            return 0;
        } else {
            usage(stderr);
            return 2;
        }
    }
    if (!unix_path == !udp || count < 1 || !(timeout_s > 0)) {
        usage(stderr);
        return 2;
    }

    tcc *cl = NULL;
    int rc;
    if (unix_path) {
        rc = tcc_open_unix(unix_path, &cl);
    } else {
        char host[256];
        uint16_t port;
        if (split_hostport(udp, host, sizeof host, &port) != 0) {
            fprintf(stderr, "print_poses: bad HOST[:PORT] '%s'\n", udp);
            return 2;
        }
        rc = tcc_open_udp(host, port, 0, TCW_OPT_STATUS | (raw ? TCW_OPT_RAW : 0), &cl);
    }
    if (rc < 0) {
        fprintf(stderr, "print_poses: %s%s%s\n", tcc_strerror(rc), rc == TCC_ERR_SYS ? ": " : "",
                rc == TCC_ERR_SYS ? strerror(errno) : "");
        return 1;
    }
    if (unix_path && raw) {
        tcw_msg sub;
        tcw_msg_init(&sub, TCW_SUBSCRIBE, 0);
        sub.u.subscribe.options = TCW_OPT_RAW | TCW_OPT_STATUS;
        tcc_send_control(cl, &sub, NULL);
    }

    /* tcc_next() runs the UDP handshake and lease renewals while it waits. */
    const int timeout_ms = (int)(timeout_s * 1000);
    char units[TCW_UNITS_STR_MAX + 1] = "?";
    long printed = 0;
    int exit_code = 1;
    while (printed < count) {
        tcw_msg m;
        rc = tcc_next(cl, &m, timeout_ms);
        if (rc == 0) {
            fprintf(stderr, "print_poses: no message for %.1f s\n", timeout_s);
            break;
        }
        if (rc < 0) {
            fprintf(stderr, "print_poses: %s\n", tcc_strerror(rc));
            break;
        }
        if (m.type == TCW_STATUS) {
            /* Strings from the network: keep only printable ASCII for the terminal. */
            size_t j = 0;
            for (const char *s = m.u.status.units; *s && j + 1 < sizeof units; s++)
                units[j++] = (*s >= 0x20 && *s < 0x7f) ? *s : '?';
            units[j] = '\0';
        } else if (m.type == TCW_ERROR) {
            fprintf(stderr, "print_poses: daemon error %s\n", tcw_error_name(m.u.error.code));
        } else if (m.type == TCW_POSE) {
            const tcw_pose *p = &m.u.pose;
            printf("Tracker sensor %u frame %u: pos (%9.4f, %9.4f, %9.4f) %s, "
                   "quat (%7.4f, %7.4f, %7.4f, %7.4f), level %u %s\n",
                   p->sensor, (unsigned)p->frame, p->pose.p.x, p->pose.p.y, p->pose.p.z, units,
                   p->pose.q.w, p->pose.q.x, p->pose.q.y, p->pose.q.z, p->level,
                   tcw_region_name(p->region));
            if (p->flags & TCW_PF_RAW)
                printf("    raw: pos (%9.4f, %9.4f, %9.4f), quat (%7.4f, %7.4f, %7.4f, %7.4f)\n",
                       p->raw.p.x, p->raw.p.y, p->raw.p.z, p->raw.q.w, p->raw.q.x, p->raw.q.y,
                       p->raw.q.z);
            printed++;
        }
    }
    if (printed == count)
        exit_code = 0;
    tcc_close(cl);
    return exit_code;
}
