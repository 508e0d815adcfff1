/*
 * main_unit.c - the unit on the bus (app.h): poll the CAN link, hand frames to the app,
 * send what it answers. A boot-up heartbeat when the bus comes up, then the state.
 */
#include "app.h"
#include "canlink.h"

#ifndef UNIT_NODE
#define UNIT_NODE 1
#endif

extern const gainset_t *const gainset_default;     /* NULL unless built with GAINSET=doc.json */
extern const int32_t setpoint_default;

static app_t app;

int main(void)
{
    can_frame_t in, out;
    int opened;

    app_init(&app, UNIT_NODE, gainset_default, setpoint_default);
    can_link_init();
    for (;;) {
        if (can_link_recv(&in, &opened)) {
            if (app_on_frame(&app, &in, &out)) {
                can_link_send(&out);
            }
        } else if (opened) {
            app_heartbeat(&app, 1, &out);
            can_link_send(&out);
            app_heartbeat(&app, 0, &out);
            can_link_send(&out);
        }
    }
}
