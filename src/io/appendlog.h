/* appendlog — an append-only journal file: every record is one write() followed by fsync(),
 * so after a crash the file holds every record that was acknowledged, plus at most one torn
 * record at the end (which the reader drops, see io/acqlog.h). */
#ifndef TC_APPENDLOG_H
#define TC_APPENDLOG_H

#include <stddef.h>

typedef struct {
    int fd;
    char path[4096];
} tc_appendlog;

/* Create a new journal whose first bytes are header (written atomically: temp + rename, so
 * a journal never exists without its whole header). Fails if path exists. */
int tc_appendlog_create(tc_appendlog *out_log, const char *path, const char *header, size_t len,
                        char *err, size_t errlen);
/* Reopen an existing journal for appending, first cutting it to valid_len bytes (drops a
 * torn last record; fsynced). */
int tc_appendlog_reopen(tc_appendlog *out_log, const char *path, size_t valid_len, char *err,
                        size_t errlen);
/* Append one record and fsync it. Returns 0 or -1 with err. */
int tc_appendlog_append(tc_appendlog *log, const char *rec, size_t len, char *err, size_t errlen);
void tc_appendlog_close(tc_appendlog *log);

#endif
