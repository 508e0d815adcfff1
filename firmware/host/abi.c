/*
 * abi.c - sizes and build options of the host library, so that its ctypes mirror
 * (tools/fwharness.py) can check it lays the structs out as the compiler did.
 */
#include <stddef.h>

#include "app.h"
#include "slcan.h"

int fw_n_max(void);
int fw_option(int which);
size_t fw_sizeof(int which);

int fw_n_max(void)
{
    return N_MAX;
}

int fw_option(int which)
{
    switch (which) {
    case 0: return APP_STAGE_MAX;
    case 1: return APP_ACK_MAX;
    case 2: return APP_OUT_MAX;
    case 3: return APP_FAULTS;
    default: return -1;
    }
}

size_t fw_sizeof(int which)
{
    switch (which) {
    case 0: return sizeof(gainset_t);
    case 1: return sizeof(loop_q31_t);
    case 2: return sizeof(frame_t);
    case 3: return sizeof(can_frame_t);
    case 4: return sizeof(e2e_rx_t);
    case 5: return sizeof(slcan_t);
    case 6: return sizeof(app_t);
    case 7: return sizeof(app_item_t);
    case 8: return sizeof(app_ack_t);
    default: return 0;
    }
}
