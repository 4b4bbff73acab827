/* devport — termios serial port adapter (see devport.h). */
#include "daemon/devport.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <string.h>
#include <sys/file.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <unistd.h>

static speed_t baud_const(int baud)
{
    switch (baud) {
    case 2400: return B2400;
    case 4800: return B4800;
    case 9600: return B9600;
    case 19200: return B19200;
    case 38400: return B38400;
    case 57600: return B57600;
    case 115200: return B115200;
    case 230400: return B230400;
    default: return B0;
    }
}

int tcd_devport_open(const char *path, int baud, char *err, size_t errlen)
{
    int fd = open(path, O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0) {
        snprintf(err, errlen, "%s: %s", path, strerror(errno));
        return -1;
    }
    if (!isatty(fd)) {
        snprintf(err, errlen, "%s: not a terminal device", path);
        close(fd);
        return -1;
    }
    /* flock first: it also catches a second trackcald that would get past TIOCEXCL as root. */
    if (flock(fd, LOCK_EX | LOCK_NB) < 0) {
        snprintf(err, errlen, "%s: in use by another process (locked)%s", path,
                 errno == EWOULDBLOCK ? "" : strerror(errno));
        close(fd);
        return -1;
    }
    if (ioctl(fd, TIOCEXCL) < 0 && errno != ENOTTY) {
        snprintf(err, errlen, "%s: TIOCEXCL: %s", path, strerror(errno));
        close(fd);
        return -1;
    }
    struct termios t;
    if (tcgetattr(fd, &t) < 0) {
        snprintf(err, errlen, "%s: tcgetattr: %s", path, strerror(errno));
        close(fd);
        return -1;
    }
    cfmakeraw(&t);
    t.c_cflag |= CLOCAL | CREAD;
    t.c_cflag &= ~(tcflag_t)(CSTOPB | PARENB | CRTSCTS);
    t.c_cc[VMIN] = 0;
    t.c_cc[VTIME] = 0;
    speed_t sp = baud_const(baud ? baud : 9600);
    cfsetispeed(&t, sp);
    cfsetospeed(&t, sp);
    if (tcsetattr(fd, TCSANOW, &t) < 0) {
        snprintf(err, errlen, "%s: tcsetattr: %s", path, strerror(errno));
        close(fd);
        return -1;
    }
    return fd;
}

int tcd_devport_set_rts(int fd, int on)
{
    int bit = TIOCM_RTS;
    return ioctl(fd, on ? TIOCMBIS : TIOCMBIC, &bit) < 0 ? -1 : 0;
}

void tcd_devport_flush_input(int fd) { tcflush(fd, TCIFLUSH); }

void tcd_devport_close(int fd)
{
    if (fd >= 0)
        close(fd);
}
