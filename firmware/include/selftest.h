/*
 * selftest.h - a line protocol that drives the loop verbs one by one, for the tests
 * (the same interpreter runs on the host, under ASan/UBSan, and on the M0 in QEMU).
 *
 * One command per line, fields as signed decimal integers separated by spaces:
 *
 *   G slot node n sA sB sC sF sK sX sU adc_bits dac_bits adc_zero dac_zero
 *         u_min u_max u_safe version A[n*n] B[n] C[n] F[n] K[n+1]     -> "ok"
 *   I slot reset        loop_init(S, gs[slot], reset)               -> return code
 *   W slot              loop_switch(S, gs[slot])                    -> return code
 *   P y0_q              loop_set_setpoint                           -> "ok"
 *   Y adc adc ...       loop_step for each value                    -> the DAC counts
 *   H dac / R dac       loop_hold / loop_reset                      -> "ok"
 *   O                   loop_coast                                  -> "ok"
 *   S                   state: u_q dac_prev y0_q xhat[0..n-1]
 *   B count adc         count steps between bench_begin/bench_end   -> last DAC count
 *   A count adc         count (<= 32) ADC frames of gain set 0's node, samples 1..count after a
 *                       first one, through app_on_frame between the markers (a fresh app on
 *                       slot 0, the current set-point) -> frames sent
 *   M                   stack bytes used so far (painted high-water mark; -1 on the host)
 *   X status            stop with that exit status
 *
 * Replies are one line each; "err" answers a command it cannot parse.
 */
#ifndef FW_SELFTEST_H
#define FW_SELFTEST_H

/* Run commands until X or the end of the input; returns the exit status. */
int selftest_run(void);

/* Markers around the B command's steps (never inlined: a trace finds them by address). */
void bench_begin(void);
void bench_end(void);

#endif
