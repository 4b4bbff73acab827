/*
 * ptyserial.c — test-only LD_PRELOAD shim: let libserialport open a pty.
 *
 * Debian's libserialport 0.1.1 refuses a pseudo-terminal twice: its port
 * lookup lstat()s and readlink()s /sys/class/tty/<name>, which does not exist
 * for /dev/pts/N, and sp_open() reads the modem lines with TIOCMGET, which the
 * pty driver does not implement (ENOTTY). This shim fakes exactly those: a
 * sysfs link for pts devices and success for the modem-control ioctls on pty
 * slaves. It also plays a serial driver's TIOCGSERIAL/TIOCSSERIAL on pty slaves (one
 * process-wide serial_struct, so a test can see what was set: tests/check_transport.c).
 * Everything else goes to libc untouched. Never used by the daemon.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/stat.h>
#include <sys/sysmacros.h>
#include <sys/types.h>
#include <termios.h>
#include <linux/serial.h>
#include <unistd.h>

#define SYS_PTS "/sys/class/tty/pts/"
#define FAKE_LINK "../../devices/virtual/tty/pts"

/* Public symbols of the shim: they must not be static, and nothing else
 * declares them. */
int ioctl(int fd, unsigned long request, ...);
ssize_t readlink(const char *path, char *buf, size_t bufsiz);
int __lxstat(int ver, const char *path, struct stat *st);
int __lxstat64(int ver, const char *path, struct stat64 *st);
int lstat(const char *path, struct stat *st);
int lstat64(const char *path, struct stat64 *st);

static int is_fake_sysfs(const char *path)
{
    return path && strncmp(path, SYS_PTS, strlen(SYS_PTS)) == 0 && path[strlen(SYS_PTS)] != '\0' &&
           strchr(path + strlen(SYS_PTS), '/') == NULL;
}

/* UNIX98 pty slaves have majors 136..143. */
static int is_pty_slave(int fd)
{
    struct stat st;
    if (fstat(fd, &st) != 0 || !S_ISCHR(st.st_mode))
        return 0;
    unsigned maj = major(st.st_rdev);
    return maj >= 136 && maj <= 143;
}

int ioctl(int fd, unsigned long request, ...)
{
    static int (*real_ioctl)(int, unsigned long, ...);
    va_list ap;
    va_start(ap, request);
    void *arg = va_arg(ap, void *);
    va_end(ap);
    if (!real_ioctl)
        real_ioctl = (int (*)(int, unsigned long, ...))dlsym(RTLD_NEXT, "ioctl");
    int r = real_ioctl(fd, request, arg);
    if (r == 0 || (errno != ENOTTY && errno != EINVAL))
        return r;
    int saved = errno;
    if ((request == TIOCMGET || request == TIOCMSET || request == TIOCMBIS || request == TIOCMBIC) &&
        is_pty_slave(fd)) {
        if (request == TIOCMGET && arg)
            *(int *)arg = TIOCM_DTR | TIOCM_RTS | TIOCM_CTS | TIOCM_DSR | TIOCM_CAR;
        return 0;
    }
    if ((request == TIOCGSERIAL || request == TIOCSSERIAL) && arg && is_pty_slave(fd)) {
        /* a driver with some state to keep: the read-modify-write must preserve it */
        static struct serial_struct fake = {.type = 4, .baud_base = 3000000, .flags = ASYNC_SKIP_TEST};
        if (request == TIOCGSERIAL)
            memcpy(arg, &fake, sizeof fake);
        else
            memcpy(&fake, arg, sizeof fake);
        return 0;
    }
    errno = saved;
    return r;
}

ssize_t readlink(const char *path, char *buf, size_t bufsiz)
{
    static ssize_t (*real_readlink)(const char *, char *, size_t);
    if (is_fake_sysfs(path)) {
        char target[256];
        int n = snprintf(target, sizeof(target), "%s%s", FAKE_LINK, path + strlen(SYS_PTS));
        if (n < 0)
            return -1;
        size_t len = (size_t)n < bufsiz ? (size_t)n : bufsiz;
        memcpy(buf, target, len);
        return (ssize_t)len;
    }
    if (!real_readlink)
        real_readlink = (ssize_t(*)(const char *, char *, size_t))dlsym(RTLD_NEXT, "readlink");
    return real_readlink(path, buf, bufsiz);
}

static void fake_link_stat(struct stat *st)
{
    memset(st, 0, sizeof(*st));
    st->st_mode = S_IFLNK | 0777;
}

int __lxstat(int ver, const char *path, struct stat *st)
{
    static int (*real)(int, const char *, struct stat *);
    if (is_fake_sysfs(path)) {
        fake_link_stat(st);
        return 0;
    }
    if (!real)
        real = (int (*)(int, const char *, struct stat *))dlsym(RTLD_NEXT, "__lxstat");
    if (!real) { /* libc without the old entry point */
        (void)ver;
        return lstat(path, st);
    }
    return real(ver, path, st);
}

int __lxstat64(int ver, const char *path, struct stat64 *st)
{
    static int (*real)(int, const char *, struct stat64 *);
    if (is_fake_sysfs(path)) {
        memset(st, 0, sizeof(*st));
        st->st_mode = S_IFLNK | 0777;
        return 0;
    }
    if (!real)
        real = (int (*)(int, const char *, struct stat64 *))dlsym(RTLD_NEXT, "__lxstat64");
    if (!real)
        return lstat64(path, st);
    return real(ver, path, st);
}

int lstat(const char *path, struct stat *st)
{
    static int (*real)(const char *, struct stat *);
    if (is_fake_sysfs(path)) {
        fake_link_stat(st);
        return 0;
    }
    if (!real)
        real = (int (*)(const char *, struct stat *))dlsym(RTLD_NEXT, "lstat");
    return real(path, st);
}

int lstat64(const char *path, struct stat64 *st)
{
    static int (*real)(const char *, struct stat64 *);
    if (is_fake_sysfs(path)) {
        memset(st, 0, sizeof(*st));
        st->st_mode = S_IFLNK | 0777;
        return 0;
    }
    if (!real)
        real = (int (*)(const char *, struct stat64 *))dlsym(RTLD_NEXT, "lstat64");
    return real(path, st);
}
