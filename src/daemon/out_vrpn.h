/* out_vrpn — a VRPN-compatible tracker server, so stock VRPN clients (vrpn_print_devices,
 * game-engine plugins, vrpn_client_ros) receive the corrected poses.
 *
 * One TCP and one UDP socket on the same port (3883 by default). Clients arrive either
 * directly on TCP (NAME@tcp://host:port) or by a UDP "lob" asking us to connect back to a
 * TCP port of theirs. Each connection does the 24-byte cookie exchange, learns our sender
 * and type names, and then gets one "vrpn_Tracker Pos_Quat" per corrected sample (metres,
 * quaternion x,y,z,w; VRPN sensor = native sensor - 1): over UDP if the client described a
 * UDP port, else over TCP. Pings are answered with pongs; device state changes go out as
 * "vrpn_Base text_message". Everything is nonblocking; a TCP client that cannot keep up
 * (its bounded queue is full) or does not finish the handshake in time is dropped. */
#ifndef TCD_OUT_VRPN_H
#define TCD_OUT_VRPN_H

#include "daemon/loop.h"

#include <poll.h>
#include <stddef.h>
#include <stdint.h>

typedef struct tcd_vrpnout tcd_vrpnout;

int tcd_vrpnout_create(tcd_daemon *d, tcd_vrpnout **out_v, char *err, size_t errlen);
void tcd_vrpnout_destroy(tcd_vrpnout *v);
/* Poll entries: at most tcd_vrpnout_max_pollfds; dispatch gets the same slice back. */
int tcd_vrpnout_max_pollfds(const tcd_vrpnout *v);
int tcd_vrpnout_pollfds(tcd_vrpnout *v, struct pollfd *pfd, int max);
void tcd_vrpnout_dispatch(tcd_vrpnout *v, const struct pollfd *pfd, int n, int64_t now_ns);
/* One device frame's published poses (units: the calibration's). */
void tcd_vrpnout_frame(tcd_vrpnout *v, const tcw_pose *poses, int n);
/* The device state, level or calibration changed: tell every client in a text message. */
void tcd_vrpnout_status_changed(tcd_vrpnout *v);
/* Earliest handshake timeout or held-back write (vrpn_tcp_interval). */
int64_t tcd_vrpnout_deadline(const tcd_vrpnout *v);
int tcd_vrpnout_nclients(const tcd_vrpnout *v);

#endif
