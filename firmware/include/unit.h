/*
 * unit.h - what app.c and unit_stage.c share inside the unit (not part of the app API).
 */
#ifndef FW_UNIT_H
#define FW_UNIT_H

#include "app.h"

/* Load the set-point in force (a->y0_q16, Q16) into the loop in its Q sX (local_unit.loop.load_setpoint). */
void unit_load_setpoint(app_t *a);

/* Unit._step: close the open sample with a valid ADC count; frames written to out. */
int unit_step(app_t *a, int32_t adc, can_frame_t *out);

/* Unit._faulty: close the open sample with no valid measurement, counted once as fault; frames written. */
int unit_faulty(app_t *a, int fault, can_frame_t *out);

#endif
