/* check_transport — tty and libserialport transports on a pty pair.
 * The libserialport path runs in a re-executed child with the ptyserial
 * LD_PRELOAD shim (Debian's libserialport 0.1.1 cannot open a pty alone). */
#define _GNU_SOURCE
#include <check.h>
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <termios.h>
#include <unistd.h>
#include <linux/serial.h>
#include <sys/ioctl.h>

#include "transport/serialport.h"
#include "transport/transport.h"
#include "transport/tty.h"

#define SHIM_PATH TRACKCAL_BIN_DIR "/../lib/libptyserial.so"

static int open_master(char *slave, size_t len)
{
    int m = posix_openpt(O_RDWR | O_NOCTTY);
    if (m < 0 || grantpt(m) != 0 || unlockpt(m) != 0)
        return -1;
    /* raw on the master side too, so the test sees exactly what was sent */
    struct termios t;
    if (tcgetattr(m, &t) == 0) {
        cfmakeraw(&t);
        tcsetattr(m, TCSANOW, &t);
    }
    snprintf(slave, len, "%s", ptsname(m));
    return m;
}

/* Read exactly n bytes from fd-or-port within timeout_ms; returns bytes got. */
static size_t port_read_exact(tct_port *p, uint8_t *buf, size_t n, int timeout_ms)
{
    size_t got = 0;
    while (got < n) {
        struct pollfd pfd = {tct_fd(p), POLLIN, 0};
        if (poll(&pfd, 1, timeout_ms) <= 0)
            break;
        long r = tct_read(p, buf + got, n - got);
        if (r < 0)
            break;
        got += (size_t)r;
    }
    return got;
}

static size_t fd_read_exact(int fd, uint8_t *buf, size_t n, int timeout_ms)
{
    size_t got = 0;
    while (got < n) {
        struct pollfd pfd = {fd, POLLIN, 0};
        if (poll(&pfd, 1, timeout_ms) <= 0)
            break;
        ssize_t r = read(fd, buf + got, n - got);
        if (r <= 0)
            break;
        got += (size_t)r;
    }
    return got;
}

static int port_write_all(tct_port *p, const uint8_t *buf, size_t n)
{
    size_t off = 0;
    for (int tries = 0; off < n && tries < 1000; tries++) {
        long r = tct_write(p, buf + off, n - off);
        if (r < 0)
            return -1;
        off += (size_t)r;
        if (r == 0)
            usleep(1000);
    }
    return off == n ? 0 : -1;
}

/* Every byte value both ways (0x0D, 0x11, 0x13, 0x7F, 0xFF must survive).
 * Returns NULL on success, else what went wrong. */
static const char *roundtrip(int master, tct_port *p)
{
    static uint8_t all[512], back[512];
    for (int i = 0; i < 512; i++)
        all[i] = (uint8_t)(i * 7 + (i >> 8));
    if (write(master, all, sizeof(all)) != (ssize_t)sizeof(all))
        return "master write";
    if (port_read_exact(p, back, sizeof(back), 2000) != sizeof(back))
        return "port read short";
    if (memcmp(all, back, sizeof(all)) != 0)
        return "port read altered bytes";
    if (port_write_all(p, all, sizeof(all)) != 0)
        return "port write";
    memset(back, 0, sizeof(back));
    if (fd_read_exact(master, back, sizeof(back), 2000) != sizeof(back))
        return "master read short";
    if (memcmp(all, back, sizeof(all)) != 0)
        return "master read altered bytes";
    return NULL;
}

START_TEST(test_select)
{
    char slave[128];
    int m = open_master(slave, sizeof(slave));
    ck_assert_int_ge(m, 0);
    ck_assert(tct_is_pty(slave));
    ck_assert_int_eq(tct_select(slave, TCT_KIND_AUTO), TCT_KIND_TTY);
    ck_assert_int_eq(tct_select(slave, TCT_KIND_SERIALPORT), TCT_KIND_SERIALPORT);
    ck_assert(!tct_is_pty("/dev/null"));
    ck_assert(!tct_is_pty("/nonexistent/port"));
    ck_assert_int_eq(tct_kind_parse("tty"), TCT_KIND_TTY);
    ck_assert_int_eq(tct_kind_parse("serialport"), TCT_KIND_SERIALPORT);
    ck_assert_int_eq(tct_kind_parse("auto"), TCT_KIND_AUTO);
    ck_assert_int_lt(tct_kind_parse("usb"), 0);
    close(m);
}
END_TEST

START_TEST(test_tty_roundtrip_lock_rts)
{
    char slave[128], err[TCT_ERR_MAX];
    int m = open_master(slave, sizeof(slave));
    ck_assert_int_ge(m, 0);
    tct_port *p = NULL;
    int r = tct_open(slave, 115200, TCT_KIND_AUTO, &p, err, sizeof(err));
    ck_assert_msg(r == TCT_OK, "open: %s", err);
    ck_assert_ptr_eq(p->ops, &tct_tty_ops);
    ck_assert_int_ge(tct_fd(p), 0);
    ck_assert_int_eq(fcntl(tct_fd(p), F_GETFL) & O_NONBLOCK, O_NONBLOCK);
    const char *why = roundtrip(m, p);
    ck_assert_msg(why == NULL, "%s", why);

    /* nothing pending: read says 0, not an error */
    uint8_t b[4];
    ck_assert_int_eq(tct_read(p, b, sizeof(b)), 0);

    /* a pty has no modem lines: reported as such, not as an error */
    ck_assert_int_eq(tct_set_rts(p, 1), TCT_NO_MODEM);
    ck_assert_int_eq(tct_set_rts(p, 0), TCT_NO_MODEM);

    /* a second opener is refused with a clear message */
    tct_port *p2 = NULL;
    err[0] = '\0';
    r = tct_open(slave, 115200, TCT_KIND_TTY, &p2, err, sizeof(err));
    ck_assert_int_eq(r, TCT_ERR_BUSY);
    ck_assert_ptr_null(p2);
    ck_assert_msg(strstr(err, "in use") != NULL, "message: %s", err);
    /* ... and the owner is undisturbed */
    why = roundtrip(m, p);
    ck_assert_msg(why == NULL, "after refused open: %s", why);

    /* flush_input discards what arrived */
    ck_assert_int_eq(write(m, "junk", 4), 4);
    struct pollfd jp = {.fd = tct_fd(p), .events = POLLIN}; /* arrived (a kernel worker delivers it) */
    ck_assert_int_eq(poll(&jp, 1, 2000), 1);
    ck_assert_int_eq(tct_flush_input(p), TCT_OK);
    ck_assert_int_eq(tct_read(p, b, sizeof(b)), 0);

    /* closing releases the lock */
    tct_close(p);
    r = tct_open(slave, 9600, TCT_KIND_TTY, &p, err, sizeof(err));
    ck_assert_msg(r == TCT_OK, "reopen: %s", err);

    /* the other end hanging up is reported as closed */
    close(m);
    long rr = 0;
    for (int i = 0; i < 100 && rr == 0; i++) {
        rr = tct_read(p, b, sizeof(b));
        if (rr == 0)
            usleep(1000);
    }
    ck_assert_int_eq(rr, TCT_ERR_CLOSED);
    tct_close(p);
}
END_TEST

START_TEST(test_tty_bad_args)
{
    char err[TCT_ERR_MAX];
    tct_port *p = (tct_port *)0x1;
    ck_assert_int_eq(tct_open("/nonexistent/ttyX", 38400, TCT_KIND_TTY, &p, err, sizeof(err)),
                     TCT_ERR_OPEN);
    ck_assert_ptr_null(p);
    ck_assert_ptr_nonnull(strstr(err, "/nonexistent/ttyX"));
    ck_assert_int_eq(tct_open("/dev/null", 38400, TCT_KIND_TTY, &p, err, sizeof(err)), TCT_ERR_OPEN);
    ck_assert_ptr_nonnull(strstr(err, "not a terminal"));
    char slave[128];
    int m = open_master(slave, sizeof(slave));
    ck_assert_int_eq(tct_open(slave, 12345, TCT_KIND_TTY, &p, err, sizeof(err)), TCT_ERR_ARG);
    ck_assert_ptr_nonnull(strstr(err, "baud"));
    ck_assert_int_eq(tct_open("", 38400, TCT_KIND_AUTO, &p, err, sizeof(err)), TCT_ERR_ARG);
    close(m);
}
END_TEST

START_TEST(test_tty_adopt)
{
    char slave[128], err[TCT_ERR_MAX];
    int m = open_master(slave, sizeof(slave));
    ck_assert_int_ge(m, 0);
    int fd = open(slave, O_RDWR | O_NOCTTY);
    ck_assert_int_ge(fd, 0);
    tct_port *p = NULL;
    ck_assert_int_eq(tct_tty_adopt(fd, slave, 57600, &p, err, sizeof(err)), TCT_OK);
    ck_assert_int_eq(tct_fd(p), fd);
    const char *why = roundtrip(m, p);
    ck_assert_msg(why == NULL, "%s", why);
    /* the adopted fd holds the lock like an opened one */
    tct_port *p2 = NULL;
    ck_assert_int_eq(tct_open(slave, 57600, TCT_KIND_TTY, &p2, err, sizeof(err)), TCT_ERR_BUSY);
    tct_close(p);
    int notty = open("/dev/null", O_RDWR);
    ck_assert_int_eq(tct_tty_adopt(notty, "/dev/null", 57600, &p, err, sizeof(err)), TCT_ERR_OPEN);
    ck_assert_ptr_null(p);
    close(m);
}
END_TEST

/* Without the shim, Debian's libserialport refuses a pty; the message says what to do. */
START_TEST(test_serialport_without_shim)
{
    const char *pre = getenv("LD_PRELOAD");
    if (pre && strstr(pre, "ptyserial")) /* somebody preloaded it for us: nothing to show */
        return;
    char slave[128], err[TCT_ERR_MAX];
    int m = open_master(slave, sizeof(slave));
    tct_port *p = NULL;
    int r = tct_open(slave, 38400, TCT_KIND_SERIALPORT, &p, err, sizeof(err));
    if (r == TCT_OK) { /* a newer libserialport can: then it must work */
        const char *why = roundtrip(m, p);
        ck_assert_msg(why == NULL, "%s", why);
        tct_close(p);
    } else {
        ck_assert_int_eq(r, TCT_ERR_OPEN);
        ck_assert_msg(strstr(err, "tty transport") != NULL, "message: %s", err);
    }
    close(m);
}
END_TEST

/* Child side of the shim test: plain checks, exit code and stderr for the parent. */
static int serialport_child(void)
{
    char slave[128], err[TCT_ERR_MAX];
    int m = open_master(slave, sizeof(slave));
    if (m < 0) {
        fprintf(stderr, "child: no pty\n");
        return 2;
    }
    tct_port *p = NULL;
    int r = tct_open(slave, 115200, TCT_KIND_SERIALPORT, &p, err, sizeof(err));
    if (r != TCT_OK) {
        fprintf(stderr, "child: serialport open: %s (%d)\n", err, r);
        return 3;
    }
    if (p->ops != &tct_serialport_ops) {
        fprintf(stderr, "child: wrong ops %s\n", p->ops->name);
        return 4;
    }
    const char *why = roundtrip(m, p);
    if (why) {
        fprintf(stderr, "child: roundtrip: %s\n", why);
        return 5;
    }
    int rts = tct_set_rts(p, 1);
    if (rts != TCT_OK && rts != TCT_NO_MODEM) {
        fprintf(stderr, "child: set_rts %d\n", rts);
        return 6;
    }
    /* second openers, through either path, are refused */
    tct_port *p2 = NULL;
    r = tct_open(slave, 115200, TCT_KIND_SERIALPORT, &p2, err, sizeof(err));
    if (r != TCT_ERR_BUSY || p2 || !strstr(err, "in use")) {
        fprintf(stderr, "child: second serialport open gave %d: %s\n", r, err);
        return 7;
    }
    r = tct_open(slave, 115200, TCT_KIND_TTY, &p2, err, sizeof(err));
    if (r != TCT_ERR_BUSY || p2) {
        fprintf(stderr, "child: second tty open gave %d: %s\n", r, err);
        return 8;
    }
    why = roundtrip(m, p);
    if (why) {
        fprintf(stderr, "child: roundtrip after refused opens: %s\n", why);
        return 9;
    }
    if (write(m, "xyz", 3) != 3)
        return 10;
    struct pollfd xp = {.fd = tct_fd(p), .events = POLLIN};
    if (poll(&xp, 1, 2000) != 1)
        return 16;
    uint8_t b[8];
    if (tct_flush_input(p) != TCT_OK || tct_read(p, b, sizeof(b)) != 0) {
        fprintf(stderr, "child: flush_input did not discard\n");
        return 11;
    }
    /* The shim's driver keeps a serial_struct: low latency is added to it, nothing lost. */
    struct serial_struct ss;
    if (tct_set_low_latency(p, 1, err, sizeof err) != TCT_OK || ioctl(tct_fd(p), TIOCGSERIAL, &ss) != 0 ||
        !(ss.flags & ASYNC_LOW_LATENCY) || !(ss.flags & ASYNC_SKIP_TEST) || ss.baud_base != 3000000 ||
        ss.type != 4) {
        fprintf(stderr, "child: low latency on: flags %#x baud_base %d type %d\n", ss.flags, ss.baud_base, ss.type);
        return 13;
    }
    if (tct_set_low_latency(p, 1, err, sizeof err) != TCT_OK || tct_set_low_latency(p, 0, err, sizeof err) != TCT_OK ||
        ioctl(tct_fd(p), TIOCGSERIAL, &ss) != 0 || (ss.flags & ASYNC_LOW_LATENCY) || !(ss.flags & ASYNC_SKIP_TEST)) {
        fprintf(stderr, "child: low latency off: flags %#x\n", ss.flags);
        return 14;
    }
    tct_close(p);
    r = tct_open(slave, 38400, TCT_KIND_SERIALPORT, &p, err, sizeof(err));
    if (r != TCT_OK) {
        fprintf(stderr, "child: reopen after close: %s\n", err);
        return 12;
    }
    /* The other end goes away (an unplugged adapter): a hang-up, not "nothing to read". */
    close(m);
    struct pollfd pfd = {.fd = tct_fd(p), .events = POLLIN};
    long got = poll(&pfd, 1, 1000) == 1 ? tct_read(p, b, sizeof(b)) : 1;
    if (got != TCT_ERR_CLOSED) {
        fprintf(stderr, "child: read after the master closed gave %ld (revents %#x)\n", got, pfd.revents);
        return 15;
    }
    tct_close(p);
    return 0;
}

START_TEST(test_serialport_with_shim)
{
    struct stat st;
    ck_assert_msg(stat(SHIM_PATH, &st) == 0, "shim not built: %s", SHIM_PATH);
    pid_t pid = fork();
    ck_assert_int_ge(pid, 0);
    if (pid == 0) {
        setenv("LD_PRELOAD", SHIM_PATH, 1);
        /* sanitizer builds: the runtime need not come first for this child */
        setenv("ASAN_OPTIONS", "verify_asan_link_order=0", 1);
        setenv("CK_FORK", "no", 1);
        execl("/proc/self/exe", "check_transport", "--serialport-child", (char *)NULL);
        _exit(127);
    }
    int status = 0;
    ck_assert_int_eq(waitpid(pid, &status, 0), pid);
    ck_assert_msg(WIFEXITED(status), "child died");
    ck_assert_msg(WEXITSTATUS(status) == 0, "child failed with %d (see stderr)", WEXITSTATUS(status));
}
END_TEST

/* A plain pty has no serial driver settings: unsupported, not an error; no latency timer. */
START_TEST(test_low_latency_pty)
{
    const char *pre = getenv("LD_PRELOAD");
    if (pre && strstr(pre, "ptyserial")) /* the shim plays a driver: the child test covers it */
        return;
    char slave[128], err[TCT_ERR_MAX];
    int m = open_master(slave, sizeof(slave));
    ck_assert_int_ge(m, 0);
    tct_port *p = NULL;
    ck_assert_int_eq(tct_open(slave, 38400, TCT_KIND_TTY, &p, err, sizeof(err)), TCT_OK);
    ck_assert_int_eq(tct_set_low_latency(p, 1, err, sizeof err), TCT_UNSUPPORTED);
    ck_assert_int_eq(tct_set_low_latency(NULL, 1, err, sizeof err), TCT_ERR_ARG);
    ck_assert_int_eq(tct_latency_timer_ms(slave, NULL), -1);
    ck_assert_str_eq(tct_strerror(TCT_UNSUPPORTED), "not supported by this port");
    tct_close(p);
    close(m);
}
END_TEST

static void write_text(const char *path, const char *text)
{
    FILE *f = fopen(path, "w");
    ck_assert_ptr_nonnull(f);
    fputs(text, f);
    ck_assert_int_eq(fclose(f), 0);
}

/* The sysfs file of an FTDI adapter, in a fake /sys: found through the device's real name
 * (a /dev/serial/by-id symlink resolves to ttyUSB7), its text parsed strictly. */
START_TEST(test_latency_timer_sysfs)
{
    char root[] = "/tmp/tcal-lat.XXXXXX";
    ck_assert_ptr_nonnull(mkdtemp(root));
    char p[512], dev[512], link[512];
    const char *dirs[] = {"/class", "/class/tty", "/class/tty/ttyUSB7", "/class/tty/ttyUSB7/device", "/dev"};
    for (size_t i = 0; i < sizeof dirs / sizeof dirs[0]; i++) {
        snprintf(p, sizeof p, "%s%s", root, dirs[i]);
        ck_assert_int_eq(mkdir(p, 0700), 0);
    }
    snprintf(dev, sizeof dev, "%s/dev/ttyUSB7", root);
    write_text(dev, "");
    snprintf(link, sizeof link, "%s/dev/usb-FTDI_FT232R-if00-port0", root);
    ck_assert_int_eq(symlink("ttyUSB7", link), 0);
    snprintf(p, sizeof p, "%s/class/tty/ttyUSB7/device/latency_timer", root);
    write_text(p, "16\n");
    ck_assert_int_eq(tct_latency_timer_ms(dev, root), 16);
    ck_assert_int_eq(tct_latency_timer_ms(link, root), 16);
    write_text(p, "1\n");
    ck_assert_int_eq(tct_latency_timer_ms(link, root), 1);
    write_text(p, "garbage\n");
    ck_assert_int_eq(tct_latency_timer_ms(link, root), -1);
    unlink(p);
    ck_assert_int_eq(tct_latency_timer_ms(link, root), -1);
    snprintf(p, sizeof p, "%s/dev/ttyUSB9", root);
    ck_assert_int_eq(tct_latency_timer_ms(p, root), -1); /* no such device */

    static const struct { const char *text; int want; } cases[] = {
        {"16\n", 16}, {"1", 1}, {"0\n", 0}, {"255\n", 255}, {"256\n", -1}, {"99999999999\n", -1},
        {"", -1}, {"\n", -1}, {"-1\n", -1}, {"16\n\n", -1}, {"16 \n", -1}, {" 16\n", -1}, {"1x", -1}};
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++)
        ck_assert_msg(tct_parse_latency_timer(cases[i].text, strlen(cases[i].text)) == cases[i].want, "'%s'",
                      cases[i].text);
    ck_assert_int_eq(tct_parse_latency_timer("16", 1), 1); /* only len bytes are read */
    ck_assert_int_eq(tct_parse_latency_timer(NULL, 3), -1);

    unlink(link);
    unlink(dev);
    const char *rm[] = {"/class/tty/ttyUSB7/device", "/class/tty/ttyUSB7", "/class/tty", "/class", "/dev", ""};
    for (size_t i = 0; i < sizeof rm / sizeof rm[0]; i++) {
        snprintf(p, sizeof p, "%s%s", root, rm[i]);
        ck_assert_int_eq(rmdir(p), 0);
    }
}
END_TEST

static Suite *transport_suite(void)
{
    Suite *s = suite_create("transport");
    TCase *tc = tcase_create("pty");
    tcase_set_timeout(tc, 20);
    tcase_add_test(tc, test_select);
    tcase_add_test(tc, test_tty_roundtrip_lock_rts);
    tcase_add_test(tc, test_tty_bad_args);
    tcase_add_test(tc, test_tty_adopt);
    tcase_add_test(tc, test_serialport_without_shim);
    tcase_add_test(tc, test_serialport_with_shim);
    tcase_add_test(tc, test_low_latency_pty);
    tcase_add_test(tc, test_latency_timer_sysfs);
    suite_add_tcase(s, tc);
    return s;
}

int main(int argc, char **argv)
{
    if (argc > 1 && !strcmp(argv[1], "--serialport-child"))
        return serialport_child();
    SRunner *sr = srunner_create(transport_suite());
    srunner_run_all(sr, CK_NORMAL);
    int failed = srunner_ntests_failed(sr);
    srunner_free(sr);
    return failed ? 1 : 0;
}
