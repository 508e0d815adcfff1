/*
 * main_unit.c - the unit on the bus (app.h): poll the CAN link, hand frames to the app and
 * to the gain-set download (sdo.h), send what they answer and the acks of staged items.
 * A boot-up heartbeat when the bus comes up, then the state.
 *
 * No timer yet: a sample whose ADC frame never comes is closed by the next SYNC (app.h),
 * not by a deadline of its own (a real part calls app_expire from a timer).
 */
#include "app.h"
#include "canlink.h"
#include "sdo.h"

#ifndef UNIT_NODE
#define UNIT_NODE 1
#endif
#ifndef UNIT_FAULT_LIMIT
#define UNIT_FAULT_LIMIT 3
#endif

extern const gainset_t *const gainset_default;     /* NULL unless built with GAINSET=doc.json */
extern const int64_t setpoint_default;           /* Q16 ADC counts from adc_zero */

static app_t app;
static sdo_t sdo;

static void send_all(const can_frame_t *out, int n)
{
    int i;

    for (i = 0; i < n; i++) {
        can_link_send(&out[i]);
    }
}

int main(void)
{
    can_frame_t in, out[APP_OUT_MAX > SDO_OUT_MAX ? APP_OUT_MAX : SDO_OUT_MAX];
    int opened;

    (void)app_init(&app, UNIT_NODE, gainset_default, setpoint_default, UNIT_FAULT_LIMIT);
    sdo_init(&sdo);
    can_link_init();
    for (;;) {
        if (can_link_recv(&in, &opened)) {
            send_all(out, in.id >= SDO_REQUEST_BASE && in.id < SDO_REQUEST_BASE + 0x80u
                              ? sdo_on_frame(&sdo, &app, &in, out) : app_on_frame(&app, &in, out));
            while (sdo_poll_ack(&app, &out[0])) {
                can_link_send(&out[0]);
            }
        } else if (opened) {
            app_heartbeat(&app, 1, &out[0]);
            can_link_send(&out[0]);
            app_heartbeat(&app, 0, &out[0]);
            can_link_send(&out[0]);
        } else {
            can_link_wait();
        }
    }
}
