/*
 * tty.h — transport over a plain POSIX terminal (termios). Works on ptys,
 * where the modem-control ioctls fail: set_rts then returns TCT_NO_MODEM.
 */
#ifndef TCT_TTY_H
#define TCT_TTY_H

#include "transport/transport.h"

extern const tct_ops tct_tty_ops;

/* Wrap an already open terminal fd (e.g. a pty slave from openpty); the port
 * takes ownership of fd. Locks and configures it like open does. */
int tct_tty_adopt(int fd, const char *name, int baud, tct_port **out_port, char *err, size_t errlen);

#endif
