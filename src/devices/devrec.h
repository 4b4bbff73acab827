/*
 * devrec.h — what every tracker lexer produces and what every start-up state
 * machine asks its caller to do.
 *
 * Both are plain caller-owned values: the device modules never allocate, never
 * touch a file descriptor and never read a clock; the daemon (or the emulator,
 * or a test) executes the actions and feeds back the bytes and the time.
 */
#ifndef TCD_DEVREC_H
#define TCD_DEVREC_H

#include <stddef.h>
#include <stdint.h>

#include "trackcal/calib.h"

/* One decoded sample. */
typedef struct {
    int sensor;      /* 0-based sensor index */
    tc_pose pose;    /* inches; w-first unit quaternion, sensor frame -> base frame */
    uint32_t flags;  /* TCD_REC_* */
} tcd_record;

enum {
    /* Fastrak: byte 2 carried a status/error letter instead of ' ';
     * the letter itself is in bits 8..15 (TCD_REC_STATUS_CHAR). */
    TCD_REC_STATUS = 1u << 0
};
#define TCD_REC_STATUS_CHAR(flags) ((char)(((flags) >> 8) & 0xFF))

/* Plausibility filter shared by the lexers: 1 if position p of a sensor jumped more than
 * limit (> 0) from its last accepted one and is to be dropped. After
 * TCD_JUMP_ACCEPT_AFTER - 1 consecutive rejections the next position is believed (the
 * sensor really moved: one fast motion must not blank it forever). The caller keeps the
 * per-sensor state last / have_last / rejects, zeroed at reset. */
#define TCD_JUMP_ACCEPT_AFTER 3
int tcd_jump_reject(tc_vec3 p, double limit, tc_vec3 *last, uint8_t *have_last, uint8_t *rejects);

/* Longest byte string a single start-up step sends. */
#define TCD_ACTION_TX_MAX 64
#define TCD_ACTION_MSG_MAX 160

enum tcd_rts { TCD_RTS_KEEP = -1, TCD_RTS_OFF = 0, TCD_RTS_ON = 1 };

/* What a start-up/shutdown step asks for. The caller applies the fields in
 * this order: set RTS, flush input, send tx[0..tx_len). Then it calls the step
 * function again when bytes arrive or at deadline_ns, whichever is first.
 * deadline_ns <= now means "call again right away". */
typedef struct {
    uint8_t tx[TCD_ACTION_TX_MAX];
    size_t tx_len;
    int rts;                  /* enum tcd_rts */
    int flush_input;          /* discard pending input before sending */
    int64_t deadline_ns;      /* monotonic time of the next call at the latest */
    int done;                 /* start-up finished: records are flowing */
    int failed;               /* start-up gave up; msg says why */
    char msg[TCD_ACTION_MSG_MAX]; /* progress or failure text for the log, may be "" */
} tcd_action;

/* Start-up state machine results (return values of the step functions). */
enum tcd_step {
    TCD_STEP_RUNNING = 0,
    TCD_STEP_DONE = 1,
    TCD_STEP_FAILED = -1,
    TCD_STEP_ERR_ARG = -2
};

#endif
