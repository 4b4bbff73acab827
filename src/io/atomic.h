/* atomic — write a whole file so readers see the old or the new content, never a mix:
 * temp file in the same directory, fsync, rename, fsync the directory. */
#ifndef TC_ATOMIC_H
#define TC_ATOMIC_H

#include <stddef.h>

/* Returns 0, or -1 with a one-line reason in err. */
int tc_atomic_write(const char *path, const void *buf, size_t len, char *err, size_t errlen);

#endif
