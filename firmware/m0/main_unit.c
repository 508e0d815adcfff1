/*
 * main_unit.c - the unit on the bus (app.h), the loop of local_unit/node.py: poll the CAN link,
 * hand frames to the app and to the gain-set download (sdo.h), send what they answer and the
 * acks of staged items; close an open sample at its deadline (app_expire, TIMER0); count the
 * frames the unit does not take and the frames the link cannot send. A boot-up heartbeat when
 * the bus comes up, then the state. Between frames the core sleeps (WFI).
 */
#include "app.h"
#include "canlink.h"
#include "sdo.h"
#include "timer.h"

#ifndef UNIT_NODE
#define UNIT_NODE 1
#endif
#ifndef UNIT_FAULT_LIMIT
#define UNIT_FAULT_LIMIT 3
#endif
#ifndef UNIT_ADC_TIMEOUT_US
#define UNIT_ADC_TIMEOUT_US 500000u     /* after SYNC opens a sample (local-unit --adc-timeout 0.5) */
#endif
typedef char unit_node[UNIT_NODE >= 1 && UNIT_NODE <= 127 ? 1 : -1];       /* app_start's range */
typedef char unit_link_events[(int)CAN_LINK_REMOTE == (int)APP_F_REMOTE && (int)CAN_LINK_EXTENDED == (int)APP_F_UNKNOWN_ID
                              && (int)CAN_LINK_OPENED >= (int)APP_FAULTS ? 1 : -1];     /* canlink.h's events */
typedef char unit_adc_timeout[UNIT_ADC_TIMEOUT_US < 1u << 21 ? 1 : -1];    /* what the deadline holds (timer.h) */

extern const gainset_t *const gainset_default;     /* NULL unless built with GAINSET=doc.json (copied, unchecked) */
extern const int64_t setpoint_default;           /* Q16 ADC counts from adc_zero */

static app_t app;                               /* zero at start: app_start needs no zeroing */
static sdo_t sdo;                               /* zero at start: sdo_init's state (sdo.h) */
static uint32_t deadline_for;                    /* ~(the sample the deadline was started for); 0: none */

/*
 * Node._track_deadline: a newly opened sample starts the deadline. app.open_sample is the last sample opened
 * (2^32 - 1 before any, app_start: the number deadline_for's 0 names; the first one opened is below 2^16, no
 * history), and a sample opens only forward of every sample before it (app.h), so a number other than the
 * one the deadline was started for is a newly opened sample. Only app_on_frame and app_expire open or close
 * a sample, and each is followed by this. The deadline is not stopped when the sample closes (Node drops it),
 * and an ADC frame with no SYNC opens and closes its sample in one call (its deadline starts all the same):
 * such a deadline passes (and every 2^16 counts after, timer.h) with nothing open, where app_expire closes
 * nothing and sends nothing (no ack waits either: every pass sends them), so the frames are Node's. A sample
 * still open is always the last one started for.
 */
static void track_deadline(void)
{
    if (deadline_for != ~app.open_sample) {
        deadline_for = ~app.open_sample;
        deadline_start(UNIT_ADC_TIMEOUT_US);
    }
}

int main(void)
{
    can_frame_t in, out[APP_OUT_MAX > SDO_OUT_MAX ? APP_OUT_MAX : SDO_OUT_MAX];
    int event, n, i;

    /* the built-in set runs only once the chip's own check of a downloaded one passed it (the loop's sums rely on
     * its int64 bounds, loop.c): else pre-operational, waiting for a download */
    (void)app_start(&app, UNIT_NODE, gainset_default && sdo_check(gainset_default, UNIT_NODE) == SDO_R_NONE
                    ? gainset_default : 0, setpoint_default, UNIT_FAULT_LIMIT);
    deadline_init();
    can_link_init();
    for (;;) {
        if (can_link_recv(&in, &event)) {
            n = in.id >> 7 == SDO_REQUEST_BASE >> 7     /* 0x600..0x67F: a gain-set download */
                ? sdo_on_frame(&sdo, &app, &in, out) : app_on_frame(&app, &in, out);
        } else if (event == CAN_LINK_OPENED) {
            app_heartbeat(&app, 1, &out[0]);
            app_heartbeat(&app, 0, &out[1]);
            n = 2;
        } else if (event != CAN_LINK_NONE) {
            app_count(&app, event);                 /* the fault it names (canlink.h) */
            continue;
        } else if (deadline_take()) {               /* the last sample opened is due, if still open */
            n = app_expire(&app, out);
        } else {
            can_link_wait();
            continue;
        }
        /* the n frames of out, then the acks of staged items applied or refused since (sdo_poll_ack) */
        for (i = 0; i < n || (i = 0, n = sdo_poll_ack(&app, &out[0])); i++) {
            if (can_link_send(&out[i])) {
                app_count(&app, APP_F_SEND_ERROR);
            }
        }
        track_deadline();
    }
}
