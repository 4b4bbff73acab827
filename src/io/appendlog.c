/* appendlog — O_APPEND + fsync per record. */
#include "io/appendlog.h"

#include "io/atomic.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

static int open_append(tc_appendlog *log, const char *path, char *err, size_t errlen)
{
    if (strlen(path) >= sizeof log->path) {
        snprintf(err, errlen, "%s: path too long", path);
        return -1;
    }
    log->fd = open(path, O_WRONLY | O_APPEND | O_CLOEXEC);
    if (log->fd < 0) {
        snprintf(err, errlen, "%s: cannot open for appending: %s", path, strerror(errno));
        return -1;
    }
    snprintf(log->path, sizeof log->path, "%s", path);
    return 0;
}

int tc_appendlog_create(tc_appendlog *log, const char *path, const char *header, size_t len,
                        char *err, size_t errlen)
{
    log->fd = -1;
    struct stat sb;
    if (lstat(path, &sb) == 0) {
        snprintf(err, errlen, "%s: exists already (use --resume to continue it, or remove it)", path);
        return -1;
    }
    if (tc_atomic_write(path, header, len, err, errlen) != 0)
        return -1;
    return open_append(log, path, err, errlen);
}

int tc_appendlog_reopen(tc_appendlog *log, const char *path, size_t valid_len, char *err,
                        size_t errlen)
{
    log->fd = -1;
    int fd = open(path, O_WRONLY | O_CLOEXEC);
    if (fd < 0) {
        snprintf(err, errlen, "%s: %s", path, strerror(errno));
        return -1;
    }
    struct stat sb;
    if (fstat(fd, &sb) != 0 || (size_t)sb.st_size < valid_len) {
        snprintf(err, errlen, "%s: changed while being read", path);
        close(fd);
        return -1;
    }
    if ((size_t)sb.st_size > valid_len && (ftruncate(fd, (off_t)valid_len) != 0 || fsync(fd) != 0)) {
        snprintf(err, errlen, "%s: cannot cut the torn last line: %s", path, strerror(errno));
        close(fd);
        return -1;
    }
    close(fd);
    return open_append(log, path, err, errlen);
}

int tc_appendlog_append(tc_appendlog *log, const char *rec, size_t len, char *err, size_t errlen)
{
    size_t done = 0;
    while (done < len) {
        ssize_t n = write(log->fd, rec + done, len - done);
        if (n < 0 && errno == EINTR)
            continue;
        if (n <= 0) {
            snprintf(err, errlen, "%s: write failed: %s", log->path, n < 0 ? strerror(errno) : "no progress");
            return -1;
        }
        done += (size_t)n;
    }
    if (fsync(log->fd) != 0) {
        snprintf(err, errlen, "%s: fsync failed: %s", log->path, strerror(errno));
        return -1;
    }
    return 0;
}

void tc_appendlog_close(tc_appendlog *log)
{
    if (log->fd >= 0)
        close(log->fd);
    log->fd = -1;
}
