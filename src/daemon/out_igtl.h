/* out_igtl — an OpenIGTLink server (3D Slicer's OpenIGTLinkIF, PLUS clients): one TRANSFORM
 * message per corrected sample, named per sensor (igtl_device_names, default
 * "Sensor<N>ToTracker"), translation in igtl_units (mm by default).
 *
 * TCP only, default port 18944. Messages from clients (GET_/STT_/STP_ requests, anything
 * with a well-formed header) are read and ignored; bytes that are not an OpenIGTLink header
 * close that client. A client whose bounded queue fills is dropped; nothing here waits. */
#ifndef TCD_OUT_IGTL_H
#define TCD_OUT_IGTL_H

#include "daemon/loop.h"

#include <poll.h>
#include <stddef.h>
#include <stdint.h>

typedef struct tcd_igtlout tcd_igtlout;

int tcd_igtlout_create(tcd_daemon *d, tcd_igtlout **out_g, char *err, size_t errlen);
void tcd_igtlout_destroy(tcd_igtlout *g);
int tcd_igtlout_max_pollfds(const tcd_igtlout *g);
int tcd_igtlout_pollfds(tcd_igtlout *g, struct pollfd *pfd, int max);
void tcd_igtlout_dispatch(tcd_igtlout *g, const struct pollfd *pfd, int n, int64_t now_ns);
/* One device frame's published poses (units: the calibration's). */
void tcd_igtlout_frame(tcd_igtlout *g, const tcw_pose *poses, int n);
/* Earliest write held back by igtl_interval. */
int64_t tcd_igtlout_deadline(const tcd_igtlout *g);
int tcd_igtlout_nclients(const tcd_igtlout *g);

#endif
