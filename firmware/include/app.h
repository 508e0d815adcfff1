/*
 * app.h - the unit on the bus, interim: frames in, frames out, no I/O of its own.
 *
 * NOT the sample state machine of local_unit/unit.py (that is being reworked and is
 * ported later): no SYNC deadline, no fault counters, no safe output. What it does:
 * an ADC frame of this node that decodes and passes its E2E check closes a sample:
 * a staged gain set is applied first (loop_init the first time, loop_switch after),
 * then the loop steps (or coasts with the output held when the frame flags a sensor
 * fault, over-range, or a count beyond the ADC) and one DAC frame goes out.
 */
#ifndef FW_APP_H
#define FW_APP_H

#include <stdint.h>

#include "e2e.h"
#include "frames.h"
#include "gainset.h"
#include "loop.h"

typedef struct {
    loop_q31_t loop;            /* the running loop (points at its gain set) */
    gainset_t buf[2];           /* the running gain set (unless built in) and one being received */
    const gainset_t *staged;    /* complete, waiting for the next sample boundary; NULL: none */
    e2e_rx_t adc_rx;            /* E2E check of this node's ADC frames */
    int32_t y0_q;               /* set-point for the first gain set, ADC counts from adc_zero, Q sX */
    uint16_t adc_max;           /* largest valid ADC count of the running set */
    uint8_t node;               /* 1..127 */
    uint8_t loaded;             /* a gain set is running */
    uint8_t dac_counter;        /* E2E alive counter of the DAC frames */
} app_t;

/* Start as node; gs (may be NULL: pre-operational until one is staged) is staged for the first sample. */
void app_init(app_t *a, uint8_t node, const gainset_t *gs, int32_t y0_q);

/* The buffer a gain set being received goes into (never the running one). */
gainset_t *app_staging(app_t *a);

/* A complete gain set (kept unchanged from now on) to apply at the next sample boundary. */
void app_stage(app_t *a, const gainset_t *gs);

/* One received frame; returns the number of frames written to out (0 or 1). */
int app_on_frame(app_t *a, const can_frame_t *in, can_frame_t *out);

/* The heartbeat: boot-up (state 0) when boot is set, else operational or pre-operational. */
void app_heartbeat(const app_t *a, int boot, can_frame_t *out);

#endif
