/* notify — the systemd notification protocol, by hand (no libsystemd): datagrams such as
 * "READY=1", "STOPPING=1", "WATCHDOG=1", "STATUS=..." to the socket named in $NOTIFY_SOCKET
 * (a path, or an abstract name written with a leading '@'). Silent no-op when unset. */
#ifndef TCD_NOTIFY_H
#define TCD_NOTIFY_H

#include <stdint.h>

typedef struct {
    int fd;                  /* -1 when there is no notification socket */
    int64_t watchdog_ns;     /* $WATCHDOG_USEC (0 = no watchdog); ping at half of it */
    int64_t next_ping_ns;
} tcd_notify;

/* Reads and unsets NOTIFY_SOCKET / WATCHDOG_USEC / WATCHDOG_PID (children must not inherit
 * them). Returns 0, or -1 when the variable is set but unusable (logged). */
int tcd_notify_init(tcd_notify *n);
void tcd_notify_fini(tcd_notify *n);
/* Send one state string; 0 or -1. */
int tcd_notify_send(tcd_notify *n, const char *state);
/* When to call tcd_notify_tick next (INT64_MAX = never). */
int64_t tcd_notify_deadline(const tcd_notify *n);
/* Send WATCHDOG=1 if due; healthy = 0 withholds it so systemd restarts a wedged daemon. */
void tcd_notify_tick(tcd_notify *n, int64_t now_ns, int healthy);

#endif
