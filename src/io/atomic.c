/* atomic — temp file + fsync + rename. */
#include "io/atomic.h"

#include <errno.h>
#include <fcntl.h>
#include <libgen.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

static int write_all(int fd, const char *path, const void *buf, size_t len, char *err, size_t errlen)
{
    const char *p = buf;
    while (len > 0) {
        ssize_t n = write(fd, p, len);
        if (n < 0 && errno == EINTR)
            continue;
        if (n <= 0) {
            snprintf(err, errlen, "%s: write failed: %s", path, strerror(errno));
            return -1;
        }
        p += n;
        len -= (size_t)n;
    }
    return 0;
}

/* /dev/stdout, /dev/stderr, /dev/fd/N, /proc/self/fd/N: the descriptor this process
 * already has (N), or -1. Reopening the path instead would lose its offset and O_APPEND
 * ("tcal-apply -o /dev/stdout >> log.csv" would overwrite the log). */
static int named_fd(const char *path)
{
    if (strcmp(path, "/dev/stdout") == 0)
        return 1;
    if (strcmp(path, "/dev/stderr") == 0)
        return 2;
    const char *num = strncmp(path, "/dev/fd/", 8) == 0           ? path + 8
                      : strncmp(path, "/proc/self/fd/", 14) == 0 ? path + 14
                                                                 : NULL;
    if (!num || *num < '0' || *num > '9')
        return -1;
    long v = 0;
    for (; *num >= '0' && *num <= '9'; num++)
        if ((v = v * 10 + (*num - '0')) > 1000000)
            return -1;
    return *num ? -1 : (int)v;
}

int tc_atomic_open(tc_atomic_file *f, const char *path, char *err, size_t errlen)
{
    memset(f, 0, sizeof *f);
    f->fd = -1;
    int nfd = named_fd(path);
    if (nfd >= 0) {
        f->fd = fcntl(nfd, F_DUPFD_CLOEXEC, 3);
        if (f->fd < 0) {
            snprintf(err, errlen, "%s: %s", path, strerror(errno));
            return -1;
        }
        f->through = 1;
        f->path = strdup(path);
        return 0;
    }
    struct stat st;
    if (stat(path, &st) == 0 && !S_ISREG(st.st_mode)) {
        if (S_ISDIR(st.st_mode)) {
            snprintf(err, errlen, "%s: is a directory", path);
            return -1;
        }
        /* A device such as /dev/null or /dev/stdout, a FIFO: write through it. Renaming
         * over it would replace the device node itself (as root, /dev/null). */
        f->fd = open(path, O_WRONLY);
        if (f->fd < 0) {
            snprintf(err, errlen, "%s: %s", path, strerror(errno));
            return -1;
        }
        f->through = 1;
        f->path = strdup(path); /* for messages; NULL only without memory */
        return 0;
    }
    /* A symlink: replace the file it points at and keep the link; renaming over the link
     * would replace the link itself. */
    struct stat lst;
    char *real = NULL;
    if (lstat(path, &lst) == 0 && S_ISLNK(lst.st_mode))
        real = realpath(path, NULL); /* NULL for a dangling link: then the link's own name */
    if (real) /* (a link to a device or FIFO was written through above: stat follows links) */
        path = real;
    size_t plen = strlen(path);
    f->tmp = malloc(plen + 16);
    f->path = real ? real : strdup(path);
    if (!f->tmp || !f->path) {
        snprintf(err, errlen, "%s: out of memory", path);
        free(f->tmp); /* nothing created yet: nothing to unlink */
        f->tmp = NULL;
        tc_atomic_abort(f);
        return -1;
    }
    snprintf(f->tmp, plen + 16, "%s.tmpXXXXXX", path);
    f->fd = mkstemp(f->tmp);
    if (f->fd < 0) {
        snprintf(err, errlen, "%s: cannot create temporary file: %s", path, strerror(errno));
        free(f->tmp); /* nothing to unlink */
        f->tmp = NULL;
        tc_atomic_abort(f);
        return -1;
    }
    return 0;
}

int tc_atomic_append(tc_atomic_file *f, const void *buf, size_t len, char *err, size_t errlen)
{
    return write_all(f->fd, f->path ? f->path : "output", buf, len, err, errlen);
}

int tc_atomic_commit(tc_atomic_file *f, char *err, size_t errlen)
{
    if (f->through) {
        int bad = close(f->fd) != 0;
        f->fd = -1;
        if (bad)
            snprintf(err, errlen, "%s: close failed: %s", f->path ? f->path : "output", strerror(errno));
        tc_atomic_abort(f);
        return bad ? -1 : 0;
    }
    /* mkstemp makes 0600; a calibration or data file is meant to be shared read-only. */
    if (fchmod(f->fd, 0644) != 0 || fsync(f->fd) != 0) {
        snprintf(err, errlen, "%s: %s", f->path, strerror(errno));
        tc_atomic_abort(f);
        return -1;
    }
    int bad = close(f->fd) != 0;
    f->fd = -1;
    if (bad) {
        snprintf(err, errlen, "%s: close failed: %s", f->path, strerror(errno));
        tc_atomic_abort(f);
        return -1;
    }
    if (rename(f->tmp, f->path) != 0) {
        snprintf(err, errlen, "%s: rename failed: %s", f->path, strerror(errno));
        tc_atomic_abort(f);
        return -1;
    }
    free(f->tmp);
    f->tmp = NULL; /* renamed: nothing to unlink */
    int dfd = open(dirname(f->path), O_RDONLY | O_DIRECTORY); /* dirname may modify path */
    if (dfd >= 0) {
        fsync(dfd); /* best effort: the rename is what makes it atomic */
        close(dfd);
    }
    tc_atomic_abort(f);
    return 0;
}

void tc_atomic_abort(tc_atomic_file *f)
{
    if (f->fd >= 0)
        close(f->fd);
    if (f->tmp)
        unlink(f->tmp);
    free(f->tmp);
    free(f->path);
    memset(f, 0, sizeof *f);
    f->fd = -1;
}

int tc_atomic_write(const char *path, const void *buf, size_t len, char *err, size_t errlen)
{
    tc_atomic_file f;
    if (tc_atomic_open(&f, path, err, errlen) != 0)
        return -1;
    if (tc_atomic_append(&f, buf, len, err, errlen) != 0) {
        tc_atomic_abort(&f);
        return -1;
    }
    return tc_atomic_commit(&f, err, errlen);
}
