/* devport — open a serial port for the device manager: nonblocking, raw 8N1, exclusive
 * (TIOCEXCL + flock, so a second daemon on the same port fails clearly), RTS control.
 *
 * Adapter: src/transport/transport.h (tty.c / serialport.c) had not landed when the daemon
 * was written; this is the termios path only. Replace with the transport seam when it is in. */
#ifndef TCD_DEVPORT_H
#define TCD_DEVPORT_H

#include <stddef.h>

/* Returns the fd, or -1 with a reason in err. */
int tcd_devport_open(const char *path, int baud, char *err, size_t errlen);
/* Set RTS; 0, or -1 if the port has no modem control (e.g. a pty: ENOTTY). */
int tcd_devport_set_rts(int fd, int on);
void tcd_devport_flush_input(int fd);
void tcd_devport_close(int fd);

#endif
