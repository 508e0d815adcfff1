/*
 * loop.h - the local unit's control loop (twin of local_unit/loop.py), integers only.
 *
 * Per sample l, with the ADC count adc of y(l) and the DAC count applied over the last
 * sample (dac_prev, relative to dac_zero), in the Q-formats of the gain set:
 *
 *     x0(l)   = A xhat(l-1) + B u(l-1)                      prediction       (3.4)
 *     xhat(l) = x0(l) + F (y(l) - C x0(l))                  current estimate (3.4)
 *     du(l)   = K1 (y0 - y(l)) - sum_i K(i+1) (xhat_i(l) - xhat_i(l-1))      (2.12)
 *     u(l)    = sat(u(l-1) + du(l))                         velocity form    (2.13)
 *
 * Instance struct plus init / reset / step in the shape of CMSIS-DSP arm_pid_q31; like
 * arm_fir_instance_q31's pCoeffs, the instance points at its coefficients (the gain
 * set) instead of copying them, so a switch at a sample boundary swaps one pointer and
 * re-expresses the state, and a gain set being received fills another buffer.
 */
#ifndef FW_LOOP_H
#define FW_LOOP_H

#include <stdint.h>

#include "gainset.h"

#define LOOP_OK 0
#define LOOP_ERR_N (-1)         /* gain set order outside 1..N_MAX */

typedef struct {
    const gainset_t *gs;        /* coefficients and Q-formats (the caller's; unchanged while running) */
    int32_t xhat[N_MAX];        /* Q sX, current estimate xhat(l-1), ADC counts */
    int32_t x0[N_MAX];          /* Q sX, scratch: the prediction x0(l) */
    int32_t u_q;                /* Q sU, u(l-1) in DAC counts relative to dac_zero */
    int32_t dac_prev;           /* Q0, u(l-1) rounded: the DAC count relative to dac_zero */
    int32_t y0_q;               /* Q sX, set-point in ADC counts relative to adc_zero */
    int32_t u_min_q;            /* Q sU, lower output limit relative to dac_zero */
    int32_t u_max_q;            /* Q sU, upper output limit relative to dac_zero */
} loop_q31_t;

/* Run S on gs (kept by the caller); with reset_state also zero the estimate, y0 and the output. */
int loop_init(loop_q31_t *S, const gainset_t *gs, int reset_state);

/* Zero the estimate and put the output at dac (absolute DAC counts). */
void loop_reset(loop_q31_t *S, int32_t dac);

/* Make dac (absolute counts) the current output; the velocity form resumes from it (bumpless). */
void loop_hold(loop_q31_t *S, int32_t dac);

/* Set y0: ADC counts relative to adc_zero, in Q sX (saturated to int32). */
void loop_set_setpoint(loop_q31_t *S, int64_t y0_q);

/* contract.scaling.SETPOINT_SHIFT: set-points travel as ADC counts from adc_zero in Q16 */
#define LOOP_SETPOINT_SHIFT 16

/* Set y0 from y0_q16 (any int64), re-expressed in the Q sX of S's gain set (local_unit.loop.load_setpoint). */
void loop_load_setpoint(loop_q31_t *S, int64_t y0_q16);

/* Move S to the gain set gs between two samples, bumplessly (output and estimate carried over). */
int loop_switch(loop_q31_t *S, const gainset_t *gs);

/* The unit's change of gain set (Unit._apply_gainset), to a gs of order 1..N_MAX (a checked set): with no set
 * yet (S->gs NULL) loop_init(S, gs, 1); else loop_switch to a gs with S's adc_zero and dac_zero (the unit
 * refuses a set that changes the converters), y0 left as it is (the unit loads its set-point next). */
void loop_apply(loop_q31_t *S, const gainset_t *gs);

/* local_unit.loop.RESUME_ITERATIONS: 4 * contract N_MAX (8), the same at every N_MAX here */
#define LOOP_RESUME_PASSES 32

/* Take over a running plant, after loop_hold(S, dac) of the count it applies: LOOP_RESUME_PASSES observer
 * passes on the one ADC count adc with that output held (local_unit.loop.resume is the two). */
void loop_resume(loop_q31_t *S, int32_t adc);

/* A sample with no valid measurement: run the model open loop, output held. */
void loop_coast(loop_q31_t *S);

/* One sample: ADC count of y(l) in, DAC count of u(l) out (absolute counts). */
int32_t loop_step(loop_q31_t *S, int32_t adc);

#endif
