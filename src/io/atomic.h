/* atomic — write a whole file so readers see the old or the new content, never a mix:
 * temp file in the same directory, fsync, rename, fsync the directory. */
#ifndef TC_ATOMIC_H
#define TC_ATOMIC_H

#include <stddef.h>

/* Returns 0, or -1 with a one-line reason in err. */
int tc_atomic_write(const char *path, const void *buf, size_t len, char *err, size_t errlen);

/* The same for output written piece by piece: open, append..., then commit (fsync, rename:
 * the file appears complete) or abort (the temporary file goes, the old file stays). A
 * target that is not a regular file (a device, a FIFO) is written through as it comes. */
typedef struct {
    int fd;
    int through;  /* writing straight into a device / FIFO */
    char *tmp;    /* temporary path (regular targets) */
    char *path;
} tc_atomic_file;
int tc_atomic_open(tc_atomic_file *out_f, const char *path, char *err, size_t errlen);
int tc_atomic_append(tc_atomic_file *f, const void *buf, size_t len, char *err, size_t errlen);
int tc_atomic_commit(tc_atomic_file *f, char *err, size_t errlen);
void tc_atomic_abort(tc_atomic_file *f);

#endif
