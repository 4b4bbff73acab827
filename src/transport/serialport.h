/*
 * serialport.h — transport over libserialport (real serial adapters).
 * Debian's libserialport 0.1.1 cannot open a pty (no sysfs entry, TIOCMGET
 * fails); tests use tests/shim/ptyserial.c to exercise this path on a pty.
 */
#ifndef TCT_SERIALPORT_H
#define TCT_SERIALPORT_H

#include "transport/transport.h"

extern const tct_ops tct_serialport_ops;

#endif
