/*
 * unit.h - what app.c and unit_stage.c share inside the unit (not part of the app API).
 */
#ifndef FW_UNIT_H
#define FW_UNIT_H

#include "app.h"

/* Load the set-point in force (a->y0_q16, Q16) into the loop in its Q sX (local_unit.loop.load_setpoint). */
void unit_load_setpoint(app_t *a);

/*
 * Close the open sample: with adc >= 0 on that valid ADC count (Unit._step), with adc = ~fault
 * (< 0) with no valid measurement (Unit._faulty, counted once as fault): the boundary, hold or
 * the safe output, the DAC frame. Frames written to out; none with no sample open.
 */
int unit_close(app_t *a, int32_t adc, can_frame_t *out);

#endif
