/* calfile — read and write calibration blobs on disk (atomic write, bounded read). */
#ifndef TC_CALFILE_H
#define TC_CALFILE_H

#include "trackcal/calib.h"
#include <stddef.h>

#define TC_BLOB_MAX_BYTES (1024u << 20)

/* Load and validate; on failure err holds "path: reason". */
int tc_calfile_load(const char *path, tc_calib **out_calib, tc_provenance *out_prov, char *err,
                    size_t errlen);
/* Serialize and write atomically; out_id (may be NULL) gets the blob's CRC id. */
int tc_calfile_save(const char *path, const tc_calib *calib, const tc_provenance *prov,
                    uint32_t *out_id, size_t *out_size, char *err, size_t errlen);

#endif
