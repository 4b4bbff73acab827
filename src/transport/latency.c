/*
 * latency.c — the parser of a USB serial adapter's sysfs latency_timer text. Pure (bytes in,
 * a number out), so the fuzz build takes it without the transport's I/O.
 */
#include "transport/transport.h"

int tct_parse_latency_timer(const char *text, size_t len)
{
    if (!text)
        return -1;
    size_t i = 0;
    int v = 0;
    while (i < len && text[i] >= '0' && text[i] <= '9') {
        v = v * 10 + (text[i] - '0');
        if (v > 255)
            return -1;
        i++;
    }
    if (i == 0)
        return -1;
    if (i < len && text[i] == '\n')
        i++;
    return i == len ? v : -1;
}
