/*
 * tty.c — termios transport.
 */
#include "transport/tty.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <unistd.h>

typedef struct {
    tct_port base;
    int fd;
} tty_port;

static int tty_setup(int fd, const char *path, int baud, tct_port **out_port, char *err,
                     size_t errlen)
{
    char why[TCT_ERR_MAX];
    int r = tct_lock(fd, path, err, errlen);
    if (r != TCT_OK) {
        close(fd); /* the exclusive flag, if any, is another opener's: leave it */
        return r;
    }
    int fl = fcntl(fd, F_GETFL);
    if (fl < 0 || fcntl(fd, F_SETFL, fl | O_NONBLOCK) != 0) {
        if (err && errlen)
            snprintf(err, errlen, "%s: cannot make non-blocking: %s", path, strerror(errno));
        r = TCT_ERR_OPEN;
        goto fail;
    }
    r = tct_make_raw(fd, baud, why, sizeof(why));
    if (r != TCT_OK) {
        if (err && errlen)
            snprintf(err, errlen, "%s: %s", path, why);
        goto fail;
    }
    tcflush(fd, TCIOFLUSH);
    tty_port *p = calloc(1, sizeof(*p));
    if (!p) {
        if (err && errlen)
            snprintf(err, errlen, "out of memory");
        r = TCT_ERR_OPEN;
        goto fail;
    }
    p->base.ops = &tct_tty_ops;
    snprintf(p->base.path, sizeof(p->base.path), "%s", path);
    p->fd = fd;
    *out_port = &p->base;
    return TCT_OK;
fail:
    ioctl(fd, TIOCNXCL); /* ours: a pty keeps it while its master is open, later opens would fail */
    close(fd);
    return r;
}

static int tty_open(const char *spec, int baud, tct_port **out_port, char *err, size_t errlen)
{
    if (!out_port || !spec)
        return TCT_ERR_ARG;
    *out_port = NULL;
    if (!tct_speed(baud)) {
        if (err && errlen)
            snprintf(err, errlen, "%s: unsupported baud rate %d", spec, baud);
        return TCT_ERR_ARG;
    }
    int fd = open(spec, O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0) {
        int busy = errno == EBUSY; /* TIOCEXCL set by another opener */
        if (err && errlen)
            snprintf(err, errlen, "%s: %s", spec,
                     busy ? "port is in use by another process (exclusive)" : strerror(errno));
        return busy ? TCT_ERR_BUSY : TCT_ERR_OPEN;
    }
    if (!isatty(fd)) {
        if (err && errlen)
            snprintf(err, errlen, "%s: not a terminal", spec);
        close(fd);
        return TCT_ERR_OPEN;
    }
    return tty_setup(fd, spec, baud, out_port, err, errlen);
}

int tct_tty_adopt(int fd, const char *name, int baud, tct_port **out_port, char *err, size_t errlen)
{
    if (!out_port || fd < 0)
        return TCT_ERR_ARG;
    *out_port = NULL;
    if (!isatty(fd)) {
        if (err && errlen)
            snprintf(err, errlen, "%s: not a terminal", name ? name : "fd");
        close(fd);
        return TCT_ERR_OPEN;
    }
    return tty_setup(fd, name ? name : "fd", baud, out_port, err, errlen);
}

static int tty_fd(const tct_port *port) { return ((const tty_port *)port)->fd; }

static long tty_read(tct_port *port, void *buf, size_t len)
{
    tty_port *p = (tty_port *)port;
    ssize_t n = read(p->fd, buf, len);
    if (n > 0)
        return (long)n;
    if (n == 0)
        return len ? TCT_ERR_CLOSED : 0;
    if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR)
        return 0;
    return errno == EIO ? TCT_ERR_CLOSED : TCT_ERR_IO;
}

static long tty_write(tct_port *port, const void *buf, size_t len)
{
    tty_port *p = (tty_port *)port;
    ssize_t n = write(p->fd, buf, len);
    if (n >= 0)
        return (long)n;
    if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR)
        return 0;
    return errno == EIO ? TCT_ERR_CLOSED : TCT_ERR_IO;
}

static int tty_set_rts(tct_port *port, int on)
{
    tty_port *p = (tty_port *)port;
    int bits = TIOCM_RTS;
    if (ioctl(p->fd, on ? TIOCMBIS : TIOCMBIC, &bits) == 0)
        return TCT_OK;
    /* ptys have no modem lines: the caller skips the hardware reset */
    if (errno == ENOTTY || errno == EINVAL)
        return TCT_NO_MODEM;
    return TCT_ERR_IO;
}

static int tty_flush_input(tct_port *port)
{
    tty_port *p = (tty_port *)port;
    return tcflush(p->fd, TCIFLUSH) == 0 ? TCT_OK : TCT_ERR_IO;
}

static void tty_close(tct_port *port)
{
    tty_port *p = (tty_port *)port;
    /* The exclusive flag lives in the tty, which may outlive this fd (a pty
     * slave while its master is open): clear it, then close drops the flock. */
    ioctl(p->fd, TIOCNXCL);
    close(p->fd);
    free(p);
}

const tct_ops tct_tty_ops = {
    .name = "tty",
    .open = tty_open,
    .fd = tty_fd,
    .read = tty_read,
    .write = tty_write,
    .set_rts = tty_set_rts,
    .flush_input = tty_flush_input,
    .close = tty_close,
};
