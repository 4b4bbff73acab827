/* igtlin — an OpenIGTLink client's messages to our server: headers checked, bodies skipped. */
#include "daemon/igtlin.h"

#include <string.h>

void tcd_igtlin_init(tcd_igtlin *r) { memset(r, 0, sizeof *r); }

int tcd_igtlin_feed(tcd_igtlin *r, const uint8_t *b, size_t n,
                    void (*on_header)(void *ctx, const igw_header *h), void *ctx)
{
    if (r->error)
        return -1;
    size_t off = 0;
    while (off < n) {
        if (r->skip) {
            size_t k = n - off < r->skip ? n - off : (size_t)r->skip;
            r->skip -= k;
            off += k;
            continue;
        }
        size_t k = IGW_HEADER_LEN - r->hdr_len;
        if (k > n - off)
            k = n - off;
        memcpy(r->hdr + r->hdr_len, b + off, k);
        r->hdr_len += k;
        off += k;
        if (r->hdr_len < IGW_HEADER_LEN)
            break;
        igw_header h;
        int rc = igw_header_decode(r->hdr, IGW_HEADER_LEN, IGW_MAX_IN_BODY, &h);
        r->hdr_len = 0;
        if (rc != IGW_OK) {
            r->error = rc;
            return -1;
        }
        r->messages++;
        r->skip = h.body_size;
        if (on_header)
            on_header(ctx, &h);
    }
    return 0;
}
