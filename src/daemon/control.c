/* control — execute control commands for the publishers. */
#include "daemon/control.h"

#include "daemon/log.h"

#include <stdio.h>
#include <string.h>

int tcd_control_is_command(uint16_t type)
{
    return type == TCW_RELOAD || type == TCW_GET_STATUS || type == TCW_SET_LEVEL;
}

void tcd_control_error(tcw_msg *out, const tcw_msg *req, int code, const char *text)
{
    tcw_msg_init(out, TCW_ERROR, 0);
    out->u.error.code = (uint16_t)code;
    out->u.error.about_type = req->type;
    out->u.error.about_seq = req->seq;
    /* Long texts are cut to the field on purpose (the wire limit). */
    size_t n = strnlen(text, sizeof out->u.error.text - 1);
    memcpy(out->u.error.text, text, n);
    out->u.error.text[n] = 0;
}

static void ack_and_status(tcd_daemon *d, const tcw_msg *req, tcd_replies *out)
{
    tcw_msg_init(&out->msg[0], TCW_ACK, 0);
    out->msg[0].u.ack.about_type = req->type;
    out->msg[0].u.ack.about_seq = req->seq;
    tcw_msg_init(&out->msg[1], TCW_STATUS, 0);
    tcd_daemon_status(d, &out->msg[1].u.status);
    out->n = 2;
}

void tcd_control_handle(tcd_daemon *d, const tcw_msg *req, int allowed, tcd_replies *out)
{
    out->n = 0;
    if (!allowed) {
        tcd_control_error(&out->msg[0], req, TCW_E_NOT_ALLOWED, "control commands are not allowed here");
        out->n = 1;
        return;
    }
    char err[300];
    switch (req->type) {
    case TCW_GET_STATUS:
        tcw_msg_init(&out->msg[0], TCW_STATUS, 0);
        tcd_daemon_status(d, &out->msg[0].u.status);
        out->n = 1;
        return;
    case TCW_RELOAD:
        if (tcd_daemon_reload(d, err, sizeof err) < 0) {
            tcd_control_error(&out->msg[0], req, TCW_E_FAILED, err);
            out->n = 1;
            return;
        }
        ack_and_status(d, req, out);
        return;
    case TCW_SET_LEVEL: {
        int level = req->u.set_level.level;
        if (level > 3) {
            tcd_control_error(&out->msg[0], req, TCW_E_BAD_REQUEST, "level must be 0..3");
            out->n = 1;
            return;
        }
        if (tcd_calhold_set_level(&d->cal, level) < 0) {
            tcd_control_error(&out->msg[0], req, TCW_E_UNSUPPORTED, "no calibration loaded: only level 0");
            out->n = 1;
            return;
        }
        tcd_notice("correction level set to %d by a client", level);
        ack_and_status(d, req, out);
        return;
    }
    default:
        tcd_control_error(&out->msg[0], req, TCW_E_BAD_REQUEST, "not a control command");
        out->n = 1;
        return;
    }
}
