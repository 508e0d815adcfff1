/*
 * main_unit.c - the unit on the bus (app.h): poll the CAN link, hand frames to the app,
 * send what it answers. A boot-up heartbeat when the bus comes up, then the state.
 */
#include "app.h"
#include "canlink.h"

#ifndef UNIT_NODE
#define UNIT_NODE 1
#endif
#ifndef UNIT_FAULT_LIMIT
#define UNIT_FAULT_LIMIT 3
#endif

extern const gainset_t *const gainset_default;     /* NULL unless built with GAINSET=doc.json */
extern const int64_t setpoint_default;           /* Q16 ADC counts from adc_zero */

static app_t app;

int main(void)
{
    can_frame_t in, out[APP_OUT_MAX];
    int opened, i, n;

    (void)app_init(&app, UNIT_NODE, gainset_default, setpoint_default, UNIT_FAULT_LIMIT);
    can_link_init();
    for (;;) {
        if (can_link_recv(&in, &opened)) {
            n = app_on_frame(&app, &in, out);
            for (i = 0; i < n; i++) {
                can_link_send(&out[i]);
            }
        } else if (opened) {
            app_heartbeat(&app, 1, &out[0]);
            can_link_send(&out[0]);
            app_heartbeat(&app, 0, &out[0]);
            can_link_send(&out[0]);
        }
    }
}
