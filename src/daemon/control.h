/* control — RELOAD, GET_STATUS, SET_LEVEL and SUBSCRIBE-options requests, whichever
 * transport they came on. The caller encodes the replies with its own sequence numbers. */
#ifndef TCD_CONTROL_H
#define TCD_CONTROL_H

#include "daemon/loop.h"
#include "trackcal/proto.h"

typedef struct {
    tcw_msg msg[2];
    int n;
} tcd_replies;

/* 1 if type is a control command. */
int tcd_control_is_command(uint16_t type);
/* Execute req (a control command); allowed = 0 answers ERROR not-allowed. Fills out with the
 * replies (ACK then STATUS, or ERROR). STATUS replies carry msgs_lost = 0. */
void tcd_control_handle(tcd_daemon *d, const tcw_msg *req, int allowed, tcd_replies *out);
/* An ERROR reply about req. */
void tcd_control_error(tcw_msg *out, const tcw_msg *req, int code, const char *text);

#endif
